"""Pydantic v2 models of the API."""
