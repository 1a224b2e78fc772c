"""python -m guf.cli: the guf command."""

from guf.cli import main

main()
