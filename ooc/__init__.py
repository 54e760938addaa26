"""A Rambrain-style out-of-core memory manager for numpy data."""
