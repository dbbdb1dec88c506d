"""The search: LRCG-HCBS, its low level, the spatio-temporal checks, shortcut embedding, CDPS."""
