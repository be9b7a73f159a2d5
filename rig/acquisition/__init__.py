"""A session's life while it acquires, whatever its steps come from.

``lifecycle.Acquisition`` owns what every acquisition shares: the session lock, the signal
handlers, the devices, the frame writer, the status and its reason, stopping motion on the way
out. A source (``plan``, ``script``, ``wand``) says how its kind of session resumes, connects,
starts and stops, and runs its steps inside it.
"""

from rig.acquisition.lifecycle import Acquisition, Source, run
from rig.acquisition.signals import Interrupted, signals_raise_interrupted
from rig.acquisition.writer import FrameWriter

__all__ = ["Acquisition", "FrameWriter", "Interrupted", "Source", "run", "signals_raise_interrupted"]
