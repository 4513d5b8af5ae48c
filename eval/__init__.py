"""Experiments, the ``logogeo`` command line, reports and plots."""
