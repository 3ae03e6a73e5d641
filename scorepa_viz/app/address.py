"""Where a server may listen: host and port checked before anything is loaded or bound."""

from __future__ import annotations

import ipaddress
import socket


def check_serve_address(host: str, port: int, allow_remote: bool = False) -> str | None:
    """Raise ValueError (one line) for a host / port that can't or shouldn't be served on.

    port must be 0 (a free one) to 65535; host must be a name or address of this machine. A host
    other than a loopback address serves everyone who can reach this machine (the GUI has no access
    control), so it needs allow_remote; returns the warning to print then, else None.
    """
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"--port must be between 0 and 65535 (0: a free one), got {port}")
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        raise ValueError(f"--host {host!r}: not a known host name or address") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((addr[0], 0))
        except OSError:
            raise ValueError(f"--host {host}: not an address of this machine, so nothing can be served on it") from None
    if all(ipaddress.ip_address(info[4][0].split("%")[0]).is_loopback for info in infos):
        return None
    who = "every network this machine is on" if addr[0] in ("0.0.0.0", "::") else f"everyone who can reach {addr[0]}"
    if not allow_remote:
        raise ValueError(f"--host {host} serves {who}, with no access control (anyone could start sampling "
                         "and write recordings); pass --allow-remote if you mean it")
    return f"warning: serving on {host}: {who} can reach it, with no access control"
