"""``python -m spinup_poison.bench``: the speed benchmark (it lives in ``spinup_poison.benchmarks.bench``)."""

import sys

from spinup_poison.benchmarks.bench import main

if __name__ == "__main__":
    sys.exit(main())
