#!/usr/bin/env python3
"""An independent client of the navigator node.

Replays the frames an in-process run dumped (`sim ... --raw-frames`) to a
running `cleanbot-node`, speaking only Zenoh (`eclipse-zenoh`) and ROS 2 CDR
(`rosbags`), and checks that every command the node sends back equals the
in-process navigator's command for that frame, bit for bit.

    python tools/node_client_check.py RUN_DIR [--endpoint tcp/127.0.0.1:7447]

RUN_DIR holds `navigator_setup.json` and `frames/frame_N_camera.png` with
`frame_N_step.json` (the encoder reading, the clock and the command of the
step). Exit status 0 when every command matches.
"""

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

HASH = "TypeHashNotSupported"


def key(ns, topic, ros_type):
    pkg, kind, name = ros_type.split("/")
    return f"0/{ns}/{topic}/{pkg}::{kind}::dds_::{name}_/{HASH}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    ap.add_argument("--namespace", default="cleanbot")
    args = ap.parse_args()

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def header(ns, frame_id):
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame_id)

    def cdr(msg, typename):
        return bytes(ts.serialize_cdr(msg, typename))

    setup = json.loads((args.run_dir / "navigator_setup.json").read_text())
    setup["run"] = f"python-client-{time.time_ns()}"
    steps = sorted((args.run_dir / "frames").glob("frame_*_step.json"))
    if not steps:
        sys.exit(f"{args.run_dir}/frames holds no frame_N_step.json: run sim with --raw-frames")

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.endpoint]))
    session = zenoh.open(conf)
    ns = args.namespace

    alive = threading.Event()
    live = session.liveliness().declare_subscriber(
        key(ns, "navigator/alive", "std_msgs/msg/String"),
        lambda s: alive.set() if s.kind == zenoh.SampleKind.PUT else alive.clear(),
        history=True,
    )
    if not alive.wait(20):
        sys.exit(f"no navigator node on {args.endpoint}")

    replies = []
    got = threading.Condition()

    def on_step(sample):
        m = ts.deserialize_cdr(sample.payload.to_bytes(), "std_msgs/msg/String")
        with got:
            replies.append(json.loads(m.data))
            got.notify_all()

    sub = session.declare_subscriber(key(ns, "navigator/step", "std_msgs/msg/String"), on_step)

    String = T["std_msgs/msg/String"]
    answer = list(session.get(
        key(ns, "navigator/setup", "std_msgs/msg/String"),
        payload=cdr(String(data=json.dumps(setup)), "std_msgs/msg/String"),
        timeout=20.0,
    ))
    ok = [r.ok for r in answer if r.ok is not None]
    if not ok:
        sys.exit("the node did not answer the setup")
    reply = json.loads(ts.deserialize_cdr(ok[0].payload.to_bytes(), "std_msgs/msg/String").data)
    if reply.get("result") != "ready":
        sys.exit(f"setup refused: {reply}")

    block = zenoh.CongestionControl.BLOCK
    pubs = {
        t: session.declare_publisher(key(ns, t, ty), congestion_control=block)
        for t, ty in [
            ("camera/camera_info", "sensor_msgs/msg/CameraInfo"),
            ("camera/image/compressed", "sensor_msgs/msg/CompressedImage"),
            ("joint_states", "sensor_msgs/msg/JointState"),
        ]
    }
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    failures = 0
    for path in steps:
        step = json.loads(path.read_text())
        k = step["intrinsics"]
        stamp, now = step["stamp_nanos"], step["now_nanos"]
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(stamp, "camera"),
            height=k["height_px"],
            width=k["width_px"],
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([k["fx_px"], 0, k["cx_px"], 0, k["fy_px"], k["cy_px"], 0, 0, 1], dtype=np.float64),
            r=np.eye(3).ravel(),
            p=np.array([k["fx_px"], 0, k["cx_px"], 0, 0, k["fy_px"], k["cy_px"], 0, 0, 0, 1, 0], dtype=np.float64),
            binning_x=0,
            binning_y=0,
            roi=roi,
        )
        png = (path.parent / path.name.replace("_step.json", "_camera.png")).read_bytes()
        image = T["sensor_msgs/msg/CompressedImage"](
            header=header(stamp, "camera"), format="png", data=np.frombuffer(png, dtype=np.uint8)
        )
        enc = step["encoders"]
        joints = T["sensor_msgs/msg/JointState"](
            header=header(now, "base_link"),
            name=["wheel_left_joint", "wheel_right_joint"],
            position=np.array([enc["left_ticks"], enc["right_ticks"]], dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        pubs["camera/camera_info"].put(cdr(info, "sensor_msgs/msg/CameraInfo"))
        pubs["camera/image/compressed"].put(cdr(image, "sensor_msgs/msg/CompressedImage"))
        pubs["joint_states"].put(cdr(joints, "sensor_msgs/msg/JointState"))
        deadline = time.time() + 30
        with got:
            while not any(r["answers_nanos"] == now and r["run"] == setup["run"] for r in replies):
                if not got.wait(max(0.0, deadline - time.time())):
                    sys.exit(f"{path.name}: no reply from the node")
            r = next(r for r in replies if r["answers_nanos"] == now and r["run"] == setup["run"])
        if r["result"]["result"] != "stepped":
            print(f"{path.name}: the node did not step: {r['result']}")
            failures += 1
            continue
        remote, local = r["result"]["output"]["command"], step["command"]
        same = remote == local
        failures += not same
        print(
            f"{path.name}: state {r['result']['output']['state']}, "
            f"v {remote['v_mps']:.4f} m/s, w {remote['w_radps']:.4f} rad/s: "
            + ("equals the in-process command" if same else f"DIFFERS from the in-process {local}")
        )
    del sub, live
    session.close()
    if failures:
        sys.exit(f"{failures} of {len(steps)} commands differ")
    print(f"all {len(steps)} commands equal the in-process navigator's")


if __name__ == "__main__":
    main()
