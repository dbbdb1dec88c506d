"""GCS benchmarks: ``python -m gcs.bench upload``."""
