"""Summaries of finished or running run folders (tables for the README)."""
