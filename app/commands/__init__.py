"""The `dbap` CLI: `cli.main` is the entry point, and each sub-command is a module here with
`register(app)`. The doors are on top: a command may import anything in app/, and nothing imports
a command. Heavy stacks (torch, MuJoCo, viser) load inside the command that needs them, so
`dbap --help` and `dbap token` stay light (tests/test_cli_lean.py)."""
