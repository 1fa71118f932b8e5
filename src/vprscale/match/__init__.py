"""Matching: similarity matrices and top-K retrieval, the match file, sequence matching."""
