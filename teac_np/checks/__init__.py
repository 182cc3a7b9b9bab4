"""Gradient checks: finite differences, the registered checks, the report."""
