"""Policies: wrappers that act on the union space or by a fixed rule (``wrappers``), references to a
policy by a string (``references``), and policies a study trains itself (``trained``)."""
