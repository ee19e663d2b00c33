"""Run the ``contwrench`` command line tool as ``python -m contwrench_ros``."""

import sys

from contwrench_ros.cli import main

if __name__ == "__main__":
    sys.exit(main())
