"""Summaries of finished or running run folders (tables for the docs/results pages)."""
