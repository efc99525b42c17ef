"""Firmware profiles of the simulated VN-100: what each generation reports and how it prints.

``fw1`` follows AN012 (firmware 1.1.140), ``fw2`` the user manual (2.x), ``fw3`` VectorNav's current
SDK (3.x): register 44's numbers differ between them.
"""

from dataclasses import dataclass
from typing import Tuple


@dataclass(frozen=True)
class Profile:
    name: str
    model: str
    hardware_revision: int
    serial_number: str
    firmware: str
    reg44: Tuple[int, int, int]          # factory default HSIMode, HSIOutput, ConvergeRate
    error_format: str                    # "dec" or "hex" codes in $VNERR
    number_format: str                   # how registers print floats: "fixed", "exp" or "short"
    has_reg46: bool                      # register 46 reports bins (all zeros on 3.x)
    has_tar: bool
    async_rate_zero: bool                # 0 Hz accepted in register 7
    hsi_reset_readback: str              # after HSIMode 2: "previous" mode or "run"


PROFILES = {
    "fw1": Profile("fw1", "VN-100T-CR", 1, "0100001140", "1.1.140.0", (1, 3, 5), "dec", "exp",
                   True, True, False, "run"),
    "fw2": Profile("fw2", "VN-100T-CR", 4, "0100015800", "2.1.0.0", (1, 3, 5), "dec", "fixed",
                   True, True, False, "previous"),
    "fw3": Profile("fw3", "VN-100S-SMD", 8, "0100102301", "3.1.0.0", (0, 1, 5), "hex", "short",
                   False, False, True, "previous"),
}
