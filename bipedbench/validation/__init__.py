"""Validation against published results computed by nobody here (issue 9: the passive compass gait)."""
