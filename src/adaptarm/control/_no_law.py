"""The import-time placeholder of the controller step template's law slot.

:mod:`adaptarm.control._step` imports its law slot from here on its line marked ``LAW`` so
that the template itself imports; every bound copy of it replaces that line with the generated
module of a law set (:func:`adaptarm.control.law.slot_module`: the built-in laws, or a law of
the :class:`adaptarm.control.Law` interface), so nothing here is ever compiled.
"""

from adaptarm.control.law import law_at  # noqa: F401  (the slot's name for the batch)

ALLOCATES = False
PROBES = False


def _unbound(*args):  # pragma: no cover - never called: every bound copy replaces the slot
    """The law slot's functions before binding (the template itself never runs): an error."""
    raise RuntimeError("the controller step template's law slot is not bound")


law_point = law_probes = law_probe_storage = law_rate = _unbound
