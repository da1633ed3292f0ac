"""``python -m kalnav_cli`` runs the command-line interface."""

from kalnav_cli.cli.main import main

main()
