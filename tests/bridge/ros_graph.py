"""What the ROS 2 graph shows of some topics, as `ros2 topic info -v` would, via zenoh-ros2-sdk.

    python ros_graph.py --router tcp/127.0.0.1:7447 /robot_3/cmd_vel /robot_3/odom

Prints one JSON object: {topic: {"types": [...], "publishers": [{"node", "namespace", "type"}],
"subscribers": [...]}} (null for a topic nobody declared). The SDK discovers endpoints from
the rmw_zenoh liveliness tokens (`@ros2_lv/...`), the same tokens the ROS 2 tools read.
"""

import argparse
import json
import sys

from robotarium_node import SetupError, UsageError, connect, sdk_offline


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--router", required=True, help="Zenoh router endpoint, tcp/HOST:PORT")
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--timeout", type=float, default=1.0, help="liveliness query timeout, s")
    p.add_argument("topics", nargs="+")
    args = p.parse_args(argv)
    try:
        sdk = sdk_offline()
        host, port = connect(sdk, args.router)
    except (UsageError, SetupError) as exc:
        print(f"ros_graph: error: {exc}", file=sys.stderr)
        return 3
    out = {}
    for topic in args.topics:
        info = sdk.get_topic_info(topic, domain_id=args.domain, router_ip=host, router_port=port,
                                  timeout=args.timeout, verbose=True)
        if info is None:
            out[topic] = None
            continue
        side = lambda eps: [{"node": e.node_name, "namespace": e.node_namespace,
                             "type": e.topic_type} for e in eps]
        out[topic] = {"types": list(info.topic_types), "publishers": side(info.publishers),
                      "subscribers": side(info.subscribers)}
    print(json.dumps(out))
    sdk.ZenohSession.get_instance().close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
