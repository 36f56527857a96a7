"""estimator package (see README)."""
