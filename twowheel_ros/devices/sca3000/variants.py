"""
The SCA3000 variants: sensitivity, range, bandwidth, rates and features of each part.

The one table the driver, its emulator, the simulator's sensor model, the tilt
estimator and the vehicle file's validation read. From the part's datasheets: counts
per g, the normal-mode -3 dB bandwidth, the direct-read output rate in measurement
modes 0, 1 and 2, and whether the part has the temperature registers (the D01 only).
"""

import dataclasses

# A 13-bit two's complement output code, the same on every variant.
COUNT_MIN = -4096
COUNT_MAX = 4095


@dataclasses.dataclass(frozen=True)
class Sca3000Variant:
    """One SCA3000 part: its name (lower case) and datasheet figures."""

    name: str
    counts_per_g: float
    bandwidth_hz: float
    mode_rates_hz: tuple
    has_temperature: bool

    @property
    def range_g(self):
        """Return the largest specific force the 13-bit code holds, g."""
        return COUNT_MAX / self.counts_per_g


VARIANTS = {v.name: v for v in (
    Sca3000Variant('d01', 1333.0, 45.0, (250.0, 250.0, 250.0), True),
    Sca3000Variant('e02', 1000.0, 40.0, (125.0, 63.0, 125.0), False),
    Sca3000Variant('e04', 500.0, 38.0, (100.0, 50.0, 400.0), False),
    Sca3000Variant('e05', 160.0, 60.0, (200.0, 50.0, 400.0), False),
)}
VARIANT_NAMES = tuple(VARIANTS)


def variant(name):
    """Return the Sca3000Variant called `name` (any case); ValueError naming the choices."""
    key = name.lower() if isinstance(name, str) else name
    if key not in VARIANTS:
        raise ValueError(f'SCA3000 variant must be one of {", ".join(VARIANT_NAMES)}, '
                         f'got {name!r}')
    return VARIANTS[key]
