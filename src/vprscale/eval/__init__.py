"""Evaluation: metrics, bootstrap intervals, the evaluate stages, tables and figures."""
