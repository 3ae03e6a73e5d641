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
    wildcard = addr[0] in WILDCARDS
    who = ("everyone on every network this machine is on" if wildcard else f"everyone who can reach {addr[0]}")
    if not allow_remote:
        raise ValueError(f"--host {host} serves {who}, with no access control (anyone could start sampling "
                         "and write recordings); pass --allow-remote if you mean it")
    where = f" (this machine's address there: {url_host(addr[0])})" if wildcard else ""
    return (f"warning: serving on {host}, all interfaces{where}: {who} can reach it, with no access control"
            if wildcard else f"warning: serving on {host}: {who} can reach it, with no access control")


WILDCARDS = ("0.0.0.0", "::", "")  # bind addresses that mean every interface


def url_host(host: str) -> str:
    """The host to put in a URL for a server bound to `host` (an IPv6 literal in brackets).

    A wildcard (0.0.0.0, ::) is not an address a browser can open: it becomes this machine's address
    on the network its default route uses (found by a UDP "connect", which sends nothing), else
    the loopback address when the machine has no network.
    """
    if host not in WILDCARDS:
        return f"[{host}]" if ":" in host else host
    v6 = host == "::"
    try:
        with socket.socket(socket.AF_INET6 if v6 else socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("2001:db8::1" if v6 else "192.0.2.1", 9))  # documentation-only addresses (RFC 5737 / 3849)
            found = s.getsockname()[0]
    except OSError:
        found = "::1" if v6 else "127.0.0.1"
    return f"[{found}]" if v6 else found
