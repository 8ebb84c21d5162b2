"""Import MJX once without its notice that the optional Warp backend is not installed.

`mujoco.mjx` tries to import NVIDIA Warp (an optional GPU backend this package does not use) and
prints "Failed to import warp: No module named 'warp'" and the same for mujoco_warp on stdout in
every process. Only those two lines, with exactly that cause (the package is absent), are dropped;
anything else printed during the import, including a Warp that is installed but broken, is passed
through unchanged. Called first by `salamander_mjx/__init__.py`.
"""

import contextlib
import io
import sys

_ABSENT = (
    "Failed to import warp: No module named 'warp'",
    "Failed to import mujoco_warp: No module named 'warp'",
)


def without_absent_warp_notice(text: str) -> str:
    """`text` without the lines that say only that Warp is not installed."""
    return "".join(ln for ln in text.splitlines(True) if ln.rstrip("\n") not in _ABSENT)


def import_mjx() -> None:
    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    finally:
        sys.stdout.write(without_absent_warp_notice(buf.getvalue()))
