"""spinup-poison: reward-poisoning attacks on online deep RL, Spinning-Up style, in plain PyTorch."""

from setuptools import find_packages, setup

extras = {
    "mujoco": ["mujoco>=3.1", "gymnasium[mujoco]>=1.0"],
    "box2d": ["gymnasium[box2d]>=1.0"],
    # mpich from PyPI gives mpiexec and libmpi, so no system MPI is needed.
    "mpi": ["mpi4py>=3.1", "mpich"],
    # The suite also checks the import layers (import-linter) and the style (ruff), runs a grid on
    # a local Ray (loopback only) and runs on both cores (xdist).
    "test": ["pytest>=7", "pytest-xdist>=3", "hypothesis>=6", "import-linter>=2.0", "ruff>=0.6", "ray>=2.9"],
    # Grids as Ray tasks on this machine or a cluster (--backend ray).
    "ray": ["ray>=2.9"],
    # Benchmark-only: the reference we compare speed against, never a package dependency.
    "bench": ["stable-baselines3>=2.3"],
}
extras["all"] = sorted({d for k, v in extras.items() if k != "bench" for d in v})

setup(
    name="spinup_poison",
    version="0.1.0",
    description="Reward-poisoning attacks (UR, AE, AI, RF) against online deep RL learners in plain PyTorch",
    packages=find_packages(include=["spinup_poison", "spinup_poison.*"]),
    package_data={"spinup_poison": ["cli/speeds.json"]},  # measured speeds: paper list's CPU-hours
    python_requires=">=3.10",
    install_requires=[
        "torch>=2.1",
        "gymnasium>=1.0",
        "numpy>=1.24",
        "matplotlib>=3.7",
        "tqdm>=4.60",
    ],
    extras_require=extras,
)
