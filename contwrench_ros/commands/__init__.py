"""Subcommands of ``contwrench``; each module has ``add_parser(subparsers)`` and sets ``run``."""
