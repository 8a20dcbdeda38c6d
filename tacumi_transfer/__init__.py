"""tacumi-transfer: will handheld TacUMI demonstrations transfer to a robot?

The package mirrors the pipeline, one stage per subpackage:

- :mod:`tacumi_transfer.episode`     -- the HDF5 episode format (read, write, validate)
- :mod:`tacumi_transfer.sync`        -- resampling onto a common clock, clock offsets
- :mod:`tacumi_transfer.calibration` -- tracker-to-TCP, pivot, F/T payload, wrench mapping
- :mod:`tacumi_transfer.cli`         -- the ``tacumi-transfer`` command, a thin layer on top

Frames, units and labels follow ``docs/CONVENTIONS.md``.
"""

import os as _os

# MuJoCo (the optional second engine) picks its OpenGL platform when it is first imported; EGL renders the
# camera off screen without a display. Set before anything here can import it; a user's own choice wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
