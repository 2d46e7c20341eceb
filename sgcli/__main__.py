"""``python -m sgcli`` runs the command line."""

from sgcli.cli import main

main()
