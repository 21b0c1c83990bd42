"""``python -m spinup_poison.bench``: the speed benchmark (it lives in ``spinup_poison.cli.bench``)."""

import sys

from spinup_poison.cli.bench import main

if __name__ == "__main__":
    sys.exit(main())
