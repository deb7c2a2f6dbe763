"""Evaluation: scoring model outputs against instructions, rates with intervals."""
