"""`python -m hopplan` is the `hopplan` command."""

from hopplan.cli import main

main()
