"""``pm.Data`` containers whose raw ``pm.set_data`` raises a named error instead of a raw one.

``pm.set_data`` turns an array with a NaN entry into a ``numpy.ma.MaskedArray`` (PyMC's
missing values, meant for imputation of observed data; ``pm.Data`` itself refuses them),
and the shared variable keeps it. Numba cannot take a masked array as an argument, so the
next evaluation of any numba-compiled function of the model dies in numba's argument
typing (``NumbaTypeError: Unsupported array type: numpy.ma.MaskedArray``), before any
check in the graph or in the planner Op can run. A value of the wrong dtype is refused by
PyTensor with a raw ``TypeError``.

The model builders therefore register their data with :func:`checked_data`: the same
``pm.Data``, of a :class:`CheckedData` class whose ``set_value`` refuses a masked array
(naming the array and its first masked entry) and a value it cannot take (naming the
array, the dtype given and the dtype expected) with the builder's error class, before the
model is changed. PyMC keeps the class when it clones a model (``model.copy()``,
``pm.do``, ``pm.observe``, ``clone_model``). A NaN in a plain array (``shared.set_value``,
nutpie's ``with_data``, which unmasks) reaches the graph's and the Op's checks.
"""

from __future__ import annotations

import numpy as np
import pymc as pm
from pytensor.tensor.sharedvar import TensorSharedVariable

from pm_birl.errors import DemonstrationError, PMBirlError, WorldError

__all__ = ["CheckedData", "checked_data"]


class CheckedData(TensorSharedVariable):
    """A ``pm.Data`` variable whose new values are refused with a named pm_birl error.

    Subclasses set :attr:`error`, the error class of the data (:class:`WorldData`,
    :class:`PairData`).
    """

    #: The error class raised for a value this data cannot take.
    error: type[PMBirlError] = PMBirlError

    def set_value(self, new_value, borrow: bool = False) -> None:
        """Set the value, refusing masked entries and values of a dtype it cannot take.

        Parameters
        ----------
        new_value : array_like
            The new value. A ``numpy.ma.MaskedArray`` with no masked entry is taken as its
            data.
        borrow : bool
            As in :meth:`pytensor.compile.sharedvalue.SharedVariable.set_value`.

        Raises
        ------
        PMBirlError
            Of the class :attr:`error`, naming this data and the first masked entry (a NaN
            that ``pm.set_data`` masked), or the dtype given and the dtype expected. The
            value is then unchanged.
        """
        if isinstance(new_value, np.ma.MaskedArray):
            mask = np.ma.getmaskarray(new_value)
            if mask.any():
                index = tuple(int(i) for i in np.argwhere(mask)[0])
                where = ", ".join(map(str, index))
                raise self.error(
                    f"{self.name}[{where}] is NaN or missing (pm.set_data passes NaN entries "
                    f"as a masked array); {self.name} must be finite. pm_birl.swap_data "
                    "validates new data and names every kind of bad value"
                )
            new_value = np.ma.getdata(new_value)
        try:
            super().set_value(new_value, borrow=borrow)
        except TypeError:
            given = getattr(new_value, "dtype", type(new_value).__name__)
            raise self.error(
                f"{self.name} must be an array of dtype {self.type.dtype} (or one that casts "
                f"to it without loss), got {given}; pm_birl.swap_data validates new data"
            ) from None


class WorldData(CheckedData):
    """A world array of a model (:func:`~pm_birl.likelihoods.world_data`): ``WorldError``."""

    error = WorldError


class PairData(CheckedData):
    """Demonstrations, preferences or counts of a model: ``DemonstrationError``."""

    error = DemonstrationError


def checked_data(name: str, value, *, dims=None, kind: type[CheckedData]) -> CheckedData:
    """``pm.Data(name, value, dims=dims)`` in the current model, as a :class:`CheckedData`.

    Parameters
    ----------
    name : str
    value : ndarray
        The initial value, already validated by the builder.
    dims : str or sequence of str, optional
    kind : type
        :class:`WorldData` or :class:`PairData`: the error class of the data.

    Returns
    -------
    CheckedData
        The registered data variable (the same object the model holds).
    """
    var = pm.Data(name, value, dims=dims)
    if type(var) is not TensorSharedVariable:  # pragma: no cover - PyMC changed pm.Data
        raise TypeError(f"pm.Data made a {type(var).__name__}, not a TensorSharedVariable")
    var.__class__ = kind  # same layout, one method more: PyMC's clones keep the class
    return var
