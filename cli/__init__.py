"""The `mhc` command: one module per stage, each with `add_parser(subparsers)` and `run(args) -> int`."""
