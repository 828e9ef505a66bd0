"""Shipped evaluation-only policies (twin export-policy) and their model cards."""
