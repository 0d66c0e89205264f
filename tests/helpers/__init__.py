"""Shared test helpers (plain functions, importable by any test package)."""
