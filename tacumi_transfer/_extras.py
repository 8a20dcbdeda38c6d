"""Optional extras: interop libraries that the core install leaves out.

``require("rosbags", "ros")`` imports a module of an extra or raises one
:class:`MissingExtraError` line naming the extra to install, so a user without it
sees ``... needs the optional extra [ros]: pip install 'tacumi-transfer[ros]'`` with
exit status 2 rather than an ``ImportError`` traceback.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import InputError

EXTRAS: dict[str, tuple[str, ...]] = {
    "ros": ("rosbags",),
    "umi": ("zarr", "numcodecs", "imagecodecs"),
    "lerobot": ("pyarrow",),
    "rerun": ("rerun",),
    "franka": ("pylibfranka", "franky_sim"),
    "ray": ("ray",),
    "mujoco": ("mujoco",),
}
"""Each extra of pyproject.toml and the modules it provides (kept in step by a test)."""


class MissingExtraError(InputError):
    """An optional extra is not installed."""


def require(module: str, extra: str, *, purpose: str = "") -> ModuleType:
    """The imported ``module``, or a :class:`MissingExtraError` naming ``extra``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        what = purpose or "this command"
        raise MissingExtraError(f"{what} needs the optional extra [{extra}] ({module} is missing: "
                                f"{str(exc).splitlines()[0] if str(exc) else 'not importable'}); "
                                f"install it with: pip install 'tacumi-transfer[{extra}]'") from None
