"""Passwords, tokens, principals and the audit log."""
