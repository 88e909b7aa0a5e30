"""Scaled deviation units and degrees Celsius.

The library works in the reference scripts' scaled units: 0 is the ambient
20 °C and one unit is 10 °C.  These helpers convert; nothing else in the
library depends on the choice.
"""

import numpy as np

__all__ = ["scaled_to_celsius", "celsius_to_scaled", "AMBIENT_CELSIUS",
           "CELSIUS_PER_UNIT"]

#: Reference temperature (°C) of scaled value 0 and degrees per scaled unit.
AMBIENT_CELSIUS = 20.0
CELSIUS_PER_UNIT = 10.0


def scaled_to_celsius(x, ambient=AMBIENT_CELSIUS, scale=CELSIUS_PER_UNIT):
    """Convert scaled deviation units to degrees Celsius.

    Parameters
    ----------
    x : array_like
        Values in scaled units (0 = `ambient`, 1 = `ambient` + `scale`).
    ambient : float, optional
        Temperature in °C of scaled value 0 (default 20 °C).
    scale : float, optional
        Degrees Celsius per scaled unit (default 10).

    Returns
    -------
    numpy.ndarray
        ``ambient + scale * x``.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> float(dc.scaled_to_celsius(0.8))
    28.0
    """
    return ambient + scale * np.asarray(x, dtype=float)


def celsius_to_scaled(temperature, ambient=AMBIENT_CELSIUS,
                      scale=CELSIUS_PER_UNIT):
    """Convert degrees Celsius to scaled deviation units.

    Inverse of :func:`scaled_to_celsius`.

    Parameters
    ----------
    temperature : array_like
        Temperatures in °C.
    ambient : float, optional
        Temperature in °C of scaled value 0 (default 20 °C).
    scale : float, optional
        Degrees Celsius per scaled unit (default 10).

    Returns
    -------
    numpy.ndarray
        ``(temperature - ambient) / scale``.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> float(dc.celsius_to_scaled(30.0))
    1.0
    """
    return (np.asarray(temperature, dtype=float) - ambient) / scale
