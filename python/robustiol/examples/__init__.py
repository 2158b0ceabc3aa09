"""Worked examples: the paper's CSTR (:mod:`robustiol.examples.cstr`)."""
