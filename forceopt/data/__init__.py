"""Sequences, the DatasetForce reader/writer, and the synthetic benchmark generator."""
