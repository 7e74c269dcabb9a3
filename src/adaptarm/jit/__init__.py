"""The machinery under every compiled engine: binding templates to a model's kernel set (code
generation, cache keys, the first-call lock), work arrays in a compiled frame, and the one
judge of what can run compiled.

It sits below the controllers, the plants, the simulator and the real-time controller, which
all import it; it imports nothing of them.

- :func:`bind`, :func:`cache_dir`, :func:`first_call` (:mod:`adaptarm.jit.binding`);
- :func:`stack_array` (:mod:`adaptarm.jit.stack`);
- :func:`supports`, :func:`plant_kernel_model` (:mod:`adaptarm.jit.capability`).
"""

from __future__ import annotations

from .binding import bind as bind
from .binding import cache_dir as cache_dir
from .binding import first_call as first_call
from .binding import kernel_module as kernel_module
from .capability import plant_kernel_model as plant_kernel_model
from .capability import supports as supports

__all__ = ["bind", "cache_dir", "first_call", "kernel_module", "supports", "plant_kernel_model"]
