"""Opening the pages' viser server: the extra it needs, the address it binds, a port already taken."""

from __future__ import annotations

import errno
import ipaddress
import socket
import sys
import time

LOOPBACK = "127.0.0.1"
EXTRA_HINT = "pip install 'winjax[web]'"


def import_viser():
    """``viser``, or an ImportError of one line naming the extra that brings it."""
    try:
        import viser
    except ModuleNotFoundError as e:
        raise ImportError(
            f"the web pages need the 'web' extra ({EXTRA_HINT}): no module named {e.name!r}"
        ) from None
    return viser


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_port(host: str, port: int) -> None:
    """Raises ValueError (one line) if ``host:port`` cannot be bound, e.g. another server holds it.

    viser itself would move on to the next free port, and a person would open the wrong page.
    """
    if not 0 < port < 65536:
        raise ValueError(f"--port {port}: a TCP port is 1-65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # As the server will: a port left in TIME_WAIT by a closed server is free, a listening one is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise ValueError(f"port {port} on {host} is already in use: pass another --port") from None
            raise ValueError(f"cannot serve on {host}:{port}: {e.strerror or e}") from None


def free_port(host: str = LOOPBACK) -> int:
    """A port on ``host`` that nothing listens on now (for tests and benchmarks)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def host_warning(host: str, port: int) -> str | None:
    """The warning for serving on ``host`` (None for loopback)."""
    if is_loopback(host):
        return None
    return (
        f"winjax: warning: serving on {host}:{port}, reachable from other machines; the page has no "
        "authentication: anyone who reaches it can drive the recorder"
    )


def open_server(host: str, port: int, label: str):
    """A started ``viser.ViserServer`` on exactly ``host:port`` with the z axis up.

    A host other than loopback prints a warning: the pages have no authentication, so anyone who can
    reach the address can drive the recorder or read the files it shows.
    """
    viser = import_viser()
    check_port(host, port)
    warning = host_warning(host, port)
    if warning:
        print(warning, file=sys.stderr)
    server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    if server.get_port() != port:  # taken between the check and viser's bind
        server.stop()
        raise ValueError(f"port {port} on {host} is already in use: pass another --port")
    server.scene.set_up_direction("+z")
    server.gui.configure_theme(control_width="large", show_share_button=False)
    return server


def page_url(host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}"


def serve_until(until=None) -> None:
    """Blocks while the page's server runs: until Ctrl-C, or until ``until()`` is true (tests)."""
    try:
        while until is None or not until():
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
