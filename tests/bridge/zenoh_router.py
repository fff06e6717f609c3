"""A Zenoh router for the bridge end-to-end tests, run with the eclipse-zenoh package.

    python zenoh_router.py --listen tcp/127.0.0.1:7447

Router mode, listening only on the given endpoint, with multicast and gossip scouting off and
no scouting delay, so nothing outside loopback is probed. Once the listener is bound it prints
``READY <endpoint>`` on stdout (the bound locator, so ``:0`` yields the real port). It exits
with status 0 on SIGTERM or SIGINT.
"""

import argparse
import json
import signal
import sys
import time

import zenoh


def router_config(listen: str) -> "zenoh.Config":
    """The router's configuration: one listener, no scouting, read-only admin space, no shared
    memory."""
    conf = zenoh.Config()
    settings = {
        "mode": '"router"',
        "listen/endpoints": json.dumps([listen]),
        "connect/endpoints": "[]",
        "scouting/multicast/enabled": "false",
        "scouting/gossip/enabled": "false",
        "scouting/delay": "0",
        # Read-only admin space: lets us report the locator actually bound.
        "adminspace/enabled": "true",
        "adminspace/permissions/read": "true",
        "adminspace/permissions/write": "false",
        # No shared-memory transport (loopback TCP is all the tests need): with it on, the
        # Python binding leaves a `/dev/shm/<id>.zenoh` segment behind even after a clean
        # close, which only the next shared-memory zenoh process sweeps away.
        "transport/shared_memory/enabled": "false",
    }
    for key, value in settings.items():
        conf.insert_json5(key, value)
    return conf


def bound_locators(session: "zenoh.Session", timeout: float = 2.0) -> list:
    """Locators the router listens on, read from its own admin space (empty if unknown)."""
    zid = session.info.zid()
    try:
        for reply in session.get(f"@/{zid}/router", timeout=timeout):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_string())
                return list(info.get("locators", []))
    except Exception as exc:  # admin space is a convenience, never fatal
        print(f"zenoh_router: could not read admin space: {exc}", file=sys.stderr)
    return []


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", default="tcp/127.0.0.1:7447",
                        help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    parser.add_argument("--log", default="error",
                        help="zenoh log level unless RUST_LOG is set (default error)")
    args = parser.parse_args(argv)

    # a plain flag, not a threading.Event: Event.set from a signal handler can deadlock on the
    # Event's lock if the signal lands while the main thread holds it inside Event.wait
    stop = {"now": False}

    def on_signal(signum, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    zenoh.init_log_from_env_or(args.log)
    try:
        session = zenoh.open(router_config(args.listen))
    except Exception as exc:
        print(f"zenoh_router: cannot listen on {args.listen}: {exc}", file=sys.stderr)
        return 2

    try:
        endpoint = args.listen
        if endpoint.endswith(":0"):
            prefix = endpoint.rsplit(":", 1)[0] + ":"
            actual = [loc for loc in bound_locators(session) if loc.startswith(prefix)]
            if actual:
                endpoint = actual[0]
        print(f"READY {endpoint}", flush=True)
        while not stop["now"]:
            time.sleep(0.2)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
