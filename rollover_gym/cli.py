"""The ``rollover-gym`` command line."""
import sys
def main(argv=None):
    return 0
