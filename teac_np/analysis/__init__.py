"""Reading runs: plots, and helpers for the teaching notebooks."""
