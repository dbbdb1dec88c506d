"""The graph: the GVD, the LRCG built on it, joining points to it, and its local refinement."""
