"""python -m drs_smoother.cli"""
import sys

from . import main

sys.exit(main(first_run=True))
