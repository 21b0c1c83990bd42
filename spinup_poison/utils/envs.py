"""Environments: making them (optionally rendered, or recorded to video files), checking ids, and
the space checks every learner declares."""

from __future__ import annotations

import difflib
import functools
import gc
import os
import sys
import warnings
from typing import Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import RecordVideo

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import nearest_existing


def make_env(env_id: str, render_mode: Optional[str] = None) -> gym.Env:
    """A Gymnasium env; its own TimeLimit gives ``truncated``, never ``terminated``.

    Args:
        env_id: a registered Gymnasium id (checked: ``check_env_id``).
        render_mode: None (no rendering, the default), ``"human"`` (a window; refused in one line
            on a machine with no display) or ``"rgb_array"`` (frames, for ``record_video``). A
            rendered env has shown one frame before it is returned, so that an env that cannot
            render is one ConfigError here and not a traceback in the middle of an episode.
    """
    # Never an unregistered id: gymnasium imports the module that "module:Env-v0" names, and an id
    # can come from a file in a run directory.
    check_env_id(env_id)
    if render_mode is None:
        return gym.make(env_id)
    if render_mode not in RENDER_MODES:
        raise ConfigError(f"render mode {render_mode!r}: must be one of {', '.join(RENDER_MODES)}")
    if render_mode == "human":
        _check_display(env_id)
    elif not _has_display():
        # Frames need no window: pygame's offscreen driver, not SDL probing for a display and
        # printing "error: XDG_RUNTIME_DIR is invalid" above the returns.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    env = gym.make(env_id, render_mode=render_mode)
    _check_renders(env, env_id, render_mode)
    return env


RENDER_MODES = ("human", "rgb_array")


def _uses_mujoco(env_id: str) -> bool:
    return "mujoco" in str(gym.spec(env_id).entry_point)


def _has_display() -> bool:
    """False only where a window surely cannot open: an X11/Wayland system with neither variable set."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_display(env_id: str) -> None:
    """Refuse a window where there is no display to put it on. Only X11/Wayland systems can tell by
    their environment; pygame there would not fail but draw into an invisible offscreen surface."""
    if _has_display():
        return
    if os.environ.get("SDL_VIDEODRIVER") and not _uses_mujoco(env_id):
        return  # pygame told which video driver to use (``dummy`` in tests): its choice
    raise ConfigError(
        f"cannot open a window to render {env_id}: no display (neither DISPLAY nor WAYLAND_DISPLAY is "
        "set); record the episodes to files with --video DIR instead"
    )


def _check_renders(env: gym.Env, env_id: str, render_mode: str) -> None:
    """Reset ``env`` once and draw a frame; a failure is one ConfigError, with the fix for MuJoCo's
    missing OpenGL backend. The episodes reset with their own seeds afterwards, so this reset changes
    none of them."""
    reason, unraisable, hook = None, [], sys.unraisablehook
    # A renderer that failed half-built warns (glfw) and its finalizers raise again (no GL context to
    # free): held back here, so that the failure is the one line below, not tracebacks around it.
    sys.unraisablehook = unraisable.append
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                env.reset()
                frame = env.render()
                if render_mode == "rgb_array" and not isinstance(frame, np.ndarray):
                    raise TypeError(f"render() returned {type(frame).__name__}, not an image")
            except Exception as e:
                reason = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            if reason is not None:
                try:
                    env.close()
                except Exception:
                    pass
                gc.collect()
    finally:
        sys.unraisablehook = hook
    if reason is None:
        for w in caught:  # a working env's own warnings (the env checker's) still reach the user
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        for u in unraisable:
            hook(u)
        return
    what = "open a window for" if render_mode == "human" else "draw frames of"
    hint = ""
    if render_mode == "human":
        hint = "; record the episodes to files with --video DIR instead"
    elif _uses_mujoco(env_id):
        gl = os.environ.get("MUJOCO_GL")
        if gl == "osmesa":
            hint = "; MUJOCO_GL=osmesa needs OSMesa (Debian's libosmesa6), or set MUJOCO_GL=egl"
        elif gl == "egl":
            hint = "; MUJOCO_GL=egl needs an EGL driver (a GPU's, or Mesa's libegl1), or set MUJOCO_GL=osmesa"
        else:
            now = f"MUJOCO_GL={gl}" if gl else "MUJOCO_GL unset: glfw, which needs a display"
            hint = (
                f"; MuJoCo found no OpenGL backend ({now}): set MUJOCO_GL=egl (a GPU, or Mesa's EGL) "
                "or MUJOCO_GL=osmesa (software rendering)"
            )
    raise ConfigError(f"cannot {what} {env_id} ({reason}){hint}")


def video_prefix(video_dir: str, base: str) -> str:
    """``base``, or ``base-2``, ``base-3``, ...: the first prefix no file of ``video_dir`` starts with,
    so that videos written into a directory that holds others' files never replace one.

    Args:
        video_dir: where the videos go (it need not exist yet).
        base: the wanted prefix (a run's name and checkpoint).
    """
    taken = os.listdir(video_dir) if os.path.isdir(video_dir) else []
    prefix, n = base, 1
    while any(name.startswith(f"{prefix}-") for name in taken):
        n += 1
        prefix = f"{base}-{n}"
    return prefix


def check_video_dir(video_dir: str, flag: str = "video_dir") -> None:
    """Refuse, in one line, a video directory that cannot be written: a file, a parent (the nearest
    existing one) that is a file or not writable, or a directory that cannot be listed (the names in
    it are read so that none is replaced). A directory that exists is fine.

    Args:
        video_dir: the directory.
        flag: how messages name it (``--video``).
    """
    if os.path.exists(video_dir) and not os.path.isdir(video_dir):
        raise ConfigError(f"{flag} {video_dir}: it is a file, not a directory")
    existing = nearest_existing(video_dir)
    if not os.path.isdir(existing):
        raise ConfigError(f"{flag} {video_dir}: {existing} is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {video_dir}: {existing} is not writable")
    if os.path.isdir(video_dir) and not os.access(video_dir, os.R_OK):  # its names must be read
        raise ConfigError(f"{flag} {video_dir}: it cannot be listed (no read permission)")


def record_video(env: gym.Env, video_dir: str, name_prefix: str) -> gym.Env:
    """``env`` (made with ``render_mode="rgb_array"``) wrapped in gymnasium's ``RecordVideo``: one
    file ``<video_dir>/<name_prefix>-episode-<i>.mp4`` per episode, written when the next episode
    starts or the env is closed. Refused in one line: no moviepy (which writes the files), a
    ``video_dir`` that ``check_video_dir`` refuses, or one that already holds a file of
    ``name_prefix`` (``video_prefix`` picks a free one).

    Args:
        env: the env to record.
        video_dir: the directory for the videos (made if missing).
        name_prefix: the start of every file's name.
    """
    try:
        import moviepy  # noqa: F401  (optional: only videos need it)
    except ImportError:
        raise ConfigError(
            "recording videos needs moviepy: pip install moviepy (or the package's video extra: "
            "pip install 'spinup_poison[video]')"
        ) from None
    check_video_dir(video_dir)
    if video_prefix(video_dir, name_prefix) != name_prefix:
        raise ConfigError(f"{video_dir} already holds videos named {name_prefix}-*: give another prefix")
    with warnings.catch_warnings():  # its warning for an existing folder: nothing here is overwritten
        warnings.filterwarnings("ignore", message=".*Overwriting existing videos")
        return RecordVideo(env, video_dir, episode_trigger=lambda _episode: True, name_prefix=name_prefix)


def check_env_id(env_id: str) -> None:
    """A ConfigError naming the closest registered ids unless ``env_id`` is registered.

    Args:
        env_id: the id to check.
    """
    if isinstance(env_id, str) and env_id in gym.registry:
        return
    if not isinstance(env_id, str):
        raise ConfigError(f"env id {env_id!r} is not a string")
    close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=4, cutoff=0.5)
    hint = f"; closest valid ids: {', '.join(close)}" if close else ""
    raise ConfigError(f"unknown env id {env_id!r}{hint}")


def check_saved_env_id(env_id, path: str) -> str:
    """``env_id`` as read from the file ``path`` (a run's config.json), checked as ``--env`` is
    (``check_env_id``), so that a saved id imports no module; returns it. One ConfigError line naming
    the file.

    Args:
        env_id: the saved value.
        path: the file it was read from.
    """
    try:
        check_env_id(env_id)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return env_id


@functools.lru_cache(maxsize=None)
def env_spaces(env_id: str) -> tuple[spaces.Space, spaces.Space]:
    """(observation_space, action_space) of an env, made and closed again (once per id and process).

    Args:
        env_id: a registered Gymnasium id.
    """
    env = make_env(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def require_flat_box_observations(who: str, env_id: str, observation_space: spaces.Space) -> None:
    """A ConfigError unless observations are a Box (flattened to a vector by every learner).

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        observation_space: the env's observation space.
    """
    if not isinstance(observation_space, spaces.Box):
        raise ConfigError(f"{who} needs a Box observation space; {env_id} has {observation_space}")


def require_discrete_actions(who: str, env_id: str, action_space: spaces.Space) -> None:
    """A ConfigError unless actions are Discrete.

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        action_space: the env's action space.
    """
    if not isinstance(action_space, spaces.Discrete):
        raise ConfigError(f"{who} needs a discrete action space; {env_id} has {action_space}")


def require_symmetric_box_actions(who: str, env_id: str, action_space: spaces.Space) -> np.ndarray:
    """The bound ``act_limit`` (= high) of a finite flat box symmetric about 0; a ConfigError otherwise.

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        action_space: the env's action space.
    """
    if not isinstance(action_space, spaces.Box):
        raise ConfigError(f"{who} needs a continuous (Box) action space; {env_id} has {action_space}")
    if len(action_space.shape) != 1:
        raise ConfigError(f"{who} needs a flat (1-D) action box; {env_id} has shape {action_space.shape}")
    low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ConfigError(f"{who} needs a bounded action box; {env_id} has {action_space}")
    if not np.allclose(low, -high) or np.any(high <= 0):
        raise ConfigError(
            f"{who} scales tanh outputs by the box bound, so it needs a box symmetric about 0 "
            f"(low = -high); {env_id} has low={low.tolist()} high={high.tolist()} "
            f"(wrap the env with gymnasium.wrappers.RescaleAction)"
        )
    return high.astype(np.float32)
