"""Network helpers shared by the commands that bind a port (``serve``, ``ui``); imports nothing of nashlab."""

from __future__ import annotations

import ipaddress


def loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (``localhost`` or a loopback address): such a bind needs
    no token, any other does."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
