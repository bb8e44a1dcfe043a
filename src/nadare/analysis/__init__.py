"""Figures and reports from results (arrays or results directories)."""
