"""Evaluation: closed-loop episodes (paper §VI-B, Table II), sweeps, metrics and reports."""
