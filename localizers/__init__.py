"""Interchangeable localizers behind one protocol (see ``localizers.base``)."""
