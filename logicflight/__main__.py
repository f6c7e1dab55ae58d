"""`python -m logicflight` runs the logicflight command line."""

from logicflight.cli import main

main()
