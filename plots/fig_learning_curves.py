"""Learning curves (mean over seeds with a band), via the package's plot command."""

import sys

import common  # noqa: F401  (puts the repo on sys.path)

from spinup_poison.run import main

if __name__ == "__main__":
    sys.exit(main(["plot", *sys.argv[1:]]))
