"""python -m guf: the guf command."""

from guf.cli import main

main()
