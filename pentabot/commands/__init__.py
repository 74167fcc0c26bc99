"""Subcommands of the `pentabot` CLI, one module each."""
