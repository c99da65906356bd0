"""Validation against published results computed by nobody here: the passive compass gait."""
