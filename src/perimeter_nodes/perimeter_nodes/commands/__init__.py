"""Subcommands of the `perimeter` command line (one module each, each with register(subparsers))."""
