"""Scoring as the HOI literature does it: alignment, one Chamfer and F-score implementation, the body metrics and the report."""
