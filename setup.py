"""spinup-poison: reward-poisoning attacks on online deep RL, Spinning-Up style, in plain PyTorch."""

from setuptools import find_packages, setup

# rliable 1.2.0 needs arch < 8, and arch 7.x does not import with pandas 3. tabulate 0.9: the
# markdown tables' layout (disable_numparse keeps every cell as written).
REPORT = [
    "rliable==1.2.0",
    "scipy>=1.11",  # 1.11: ttest_ind confidence_interval; bootstrap for the tables' 95% intervals
    "pandas<3",
    "tabulate>=0.9",
]
# The docs site (mkdocs.yml; the suite builds it in strict mode): pages and the API reference.
DOCS = ["mkdocs>=1.6", "mkdocstrings[python]>=0.26"]
# test_policy --video: gymnasium's RecordVideo writes its MP4 files with moviepy (whose 2.x needs
# pillow < 12, so this extra can move pillow back a major version).
VIDEO = ["moviepy>=1.0"]
extras = {
    # Below 5: MuJoCo 4.x warns that the compiler's settotalmass, which sets HalfCheetah's mass in
    # gymnasium's asset, will be removed; a release without it would change or break that task.
    "mujoco": ["mujoco>=3.1,<5", "gymnasium[mujoco]>=1.0"],
    "box2d": ["gymnasium[box2d]>=1.0"],
    # mpich from PyPI gives mpiexec and libmpi, so no system MPI is needed.
    "mpi": ["mpi4py>=3.1", "mpich"],
    # The suite also checks the import layers (import-linter) and the style (ruff), runs a grid on
    # a local Ray (loopback only) and runs on both cores (xdist).
    # It also trains the --impl sb3 reference learners (the sb3 extra), so their tests never skip,
    # and records test_policy's videos (the video extra).
    "test": [
        "pytest>=7",
        "pytest-xdist>=3",
        "hypothesis>=6",
        "import-linter>=2.0",
        "ruff>=0.6",
        "ray>=2.9",
        "stable-baselines3>=2.9,<3",
        "tensorboard>=2.10",  # the trackers' tests read the event files back with its reader
        "wandb>=0.20",
        *DOCS,
        *REPORT,
        *VIDEO,
    ],
    # paper report and the items' tables: the verdicts' statistics and the tables' 95% intervals
    # (scipy), the aggregates across tasks (rliable) and the markdown tables (tabulate).
    "report": REPORT,
    # --tensorboard: event files through torch.utils.tensorboard. --wandb: W&B runs (offline by
    # default); 0.20: several runs in one process (reinit="create_new"), one per pack member.
    "tensorboard": ["tensorboard>=2.10"],
    "wandb": ["wandb>=0.20"],
    "video": VIDEO,
    "docs": DOCS,
    # Grids as Ray tasks on this machine or a cluster (--backend ray).
    "ray": ["ray>=2.9"],
    # --impl sb3: Stable-Baselines3's ddpg, td3, sac and ppo under the same attacker (algos/sb3_impl.py).
    # A 2.x range: the SB3 API sb3_impl maps onto is 2.x's; each run records its SB3 version.
    "sb3": ["stable-baselines3>=2.9,<3"],
    # Benchmark-only: the reference we compare speed against (built by sb3_impl's mapping too).
    "bench": ["stable-baselines3>=2.9,<3"],
}
extras["all"] = sorted({d for k, v in extras.items() if k != "bench" for d in v})

setup(
    name="spinup_poison",
    version="0.1.0",
    description="Reward-poisoning attacks (UR, AE, AI, RF) against online deep RL learners in plain PyTorch",
    packages=find_packages(include=["spinup_poison", "spinup_poison.*"]),
    package_data={"spinup_poison": ["paper/speeds.json"]},  # measured speeds: paper list's CPU-hours
    python_requires=">=3.10",
    install_requires=[
        "torch>=2.5",  # torch.serialization.safe_globals: checkpoints are read with weights_only
        "gymnasium>=1.0",
        "numpy>=1.24",
        "matplotlib>=3.7",
        "tqdm>=4.60",
    ],
    extras_require=extras,
)
