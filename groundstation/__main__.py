"""`python -m groundstation` runs the logicflight command line."""

from logicflight.cli import main

main()
