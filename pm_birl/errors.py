"""Named errors raised by pm_birl on bad input.

Every error is a :class:`ValueError` subclass, raised before any PyTensor or numba
compilation, and its message names the argument, the offending value (or index) and
the form that was expected.
"""

from __future__ import annotations

__all__ = [
    "PMBirlError",
    "WorldError",
    "DemonstrationError",
    "ParameterError",
    "CardError",
]


class PMBirlError(ValueError):
    """Base class of every input error raised by pm_birl."""


class WorldError(PMBirlError):
    """A world (controller graph, grid, compiled MDP arrays) is malformed.

    Raised for NaN or infinite features or transition probabilities, transition rows
    that are negative or do not sum to one, vertices with no outgoing controller,
    indices out of range, shape mismatches and a discount outside ``[0, 1)``.
    """


class DemonstrationError(PMBirlError):
    """Demonstrations do not fit the world they are used with.

    Raised for empty demonstrations, state or action indices that are negative, out of
    range or not integers, actions that are not available in their state, and length
    mismatches between states, actions and trajectory ids.
    """


class ParameterError(PMBirlError):
    """A modelling or fitting parameter is out of its domain.

    Raised for example for ``beta <= 0``, ``coverage`` outside ``(0, 1]``, an unknown
    prior name or a non-positive prior scale.
    """


class CardError(PMBirlError):
    """A model card cannot be read or does not describe a supported experiment.

    Raised for a missing or unreadable file, invalid TOML, an unknown table or key, a
    value of the wrong type or out of its range, an unsupported ``world.kind`` or
    ``model.likelihood``, and inconsistent keys (``coverage`` with ``n_trajectories``,
    two different seeds, ``truth.weights`` of the wrong length).
    """
