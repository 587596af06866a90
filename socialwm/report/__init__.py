"""Markdown reports and figures generated from artifacts (never from hand-typed numbers)."""
