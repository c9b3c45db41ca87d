"""Test helpers: the brute-force reference (importable as ``support`` under pytest)."""
