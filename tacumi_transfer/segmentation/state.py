"""Does a loaded state dict fit a module? The one check behind checkpoints and encoder weights."""

from __future__ import annotations

from collections.abc import Callable, Mapping


def state_mismatch(own: Mapping, state: Mapping, *, may_lack: Callable[[str], bool] = lambda k: False,
                   ignore: Callable[[str], bool] = lambda k: False) -> str | None:
    """``None`` if ``state`` fits ``own`` (a module's ``state_dict()``), else a summary for an error line.

    ``may_lack``: keys of ``own`` the file need not hold (a classifier head that is replaced);
    ``ignore``: keys compared on neither side (batch-norm running statistics).
    """
    missing = [k for k in own if not ignore(k) and k not in state and not may_lack(k)]
    unexpected = [k for k in state if not ignore(k) and k not in own]
    wrong = [k for k in own if not ignore(k) and k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if not (missing or unexpected or wrong):
        return None
    example = (missing or unexpected or wrong)[0]
    return (f"{len(missing)} missing, {len(unexpected)} unexpected, {len(wrong)} of the wrong shape "
            f"(e.g. {example!r})")
