"""controllers package (see README)."""
