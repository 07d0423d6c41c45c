"""Importers from published dataset formats into the episode store."""
