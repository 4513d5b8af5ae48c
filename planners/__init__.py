"""Planners behind one protocol (see ``planners.base``)."""
