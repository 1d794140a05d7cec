"""Subcommands of `magbench`, one module each."""
