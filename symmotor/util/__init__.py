"""Internal support: atomic IO, threads, plotting helpers."""
