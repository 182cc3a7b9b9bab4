"""Helpers for the tests of the analysis commands (summarize, binds)."""

from __future__ import annotations


def table_rows(text):
    """The body rows of a Markdown table, as dicts keyed by the header."""
    lines = text.strip().splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    return [dict(zip(head, (c.strip() for c in ln.strip("|").split("|")), strict=True))
            for ln in lines[2:]]
