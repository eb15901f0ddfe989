"""Indicating analysis from cylinder pressure (issue: combustion analysis)."""
