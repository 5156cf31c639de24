"""``pybullet``, imported with its C extension's banner muted: at import it writes "pybullet build time: ..."
to file descriptor 2, past Python's ``sys.stderr``, so only redirecting the descriptor around the import
stops it. Nothing a user can act on is lost; an import that fails still raises. The engine's modules take
``pybullet`` from here."""

from __future__ import annotations

import os
import sys

sys.stderr.flush()
_saved, _devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
os.dup2(_devnull, 2)
try:
    import pybullet
finally:
    os.dup2(_saved, 2)
    os.close(_saved)
    os.close(_devnull)

__all__ = ["pybullet"]
