"""Attitude Lab's browser app (viser): imports ``propagation``, never the other way round."""
