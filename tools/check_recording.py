#!/usr/bin/env python3
"""Reads a run's `run.mcap` with the MCAP project's own Python reader and
checks it against the run folder.

- Lists every channel with its schema name, encoding and message count.
- The camera images number as many as the frames the navigator got (the
  rows of trajectory.csv), and so do depth images, calibrations and
  transforms.
- One camera image and one depth image, decoded from the recording, equal
  pixel for pixel the frame dump's `frame_N_camera.png` and
  `frame_N_depth.png` of the same frame (run with `--raw-frames`).

    pip install mcap==1.6.0 mcap-protobuf-support==0.6.0 pillow
    python3 tools/check_recording.py RUN_DIR

Exits 1 on any mismatch.
"""

import collections
import glob
import io
import json
import os
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    run = sys.argv[1]
    failures = []

    def check(ok, what):
        print(("ok    " if ok else "FAIL  ") + what)
        if not ok:
            failures.append(what)

    with open(os.path.join(run, "trajectory.csv")) as f:
        frames = sum(1 for _ in f) - 1
    dumps = sorted(glob.glob(os.path.join(run, "frames", "frame_*_camera.png")))
    want_seq = int(os.path.basename(dumps[len(dumps) // 2]).split("_")[1]) if dumps else None

    counts = collections.Counter()
    schemas = {}
    stamp_of_seq = {}
    images = {}
    depths = {}
    with open(os.path.join(run, "run.mcap"), "rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        decoders = {}
        summary = reader.get_summary()
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            schemas[ch.topic] = (schema.name if schema else "", ch.message_encoding)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] += 1

            def decoded():
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                return decoders[channel.id](message.data)

            if channel.topic == "/metrics":
                m = json.loads(message.data)
                stamp_of_seq[m["seq"]] = message.log_time
            elif channel.topic == "/camera/image":
                images[message.log_time] = decoded()
            elif channel.topic == "/camera/depth":
                depths[message.log_time] = decoded()

    print(f"{'topic':24} {'schema':28} {'encoding':9} messages")
    for topic in sorted(schemas):
        name, enc = schemas[topic]
        print(f"{topic:24} {name:28} {enc:9} {counts[topic]}")
    check(frames > 0, f"the run delivered {frames} frames")
    for topic, schema in [
        ("/camera/image", "foxglove.CompressedImage"),
        ("/camera/depth", "foxglove.RawImage"),
        ("/camera/calibration", "foxglove.CameraCalibration"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/camera/annotations", "foxglove.ImageAnnotations"),
    ]:
        check(schemas.get(topic, ("",))[0] == schema, f"{topic} has schema {schema}")
        check(counts[topic] == frames, f"{topic}: {counts[topic]} messages, one per frame ({frames})")
    for topic, schema in [
        ("/scene", "foxglove.SceneUpdate"),
        ("/log", "foxglove.Log"),
        ("/paths", "foxglove.SceneUpdate"),
        ("/metrics", "cleanbot.Metrics"),
        ("/timing", "cleanbot.Timing"),
    ]:
        check(schemas.get(topic, ("",))[0] == schema and counts[topic] > 0, f"{topic} ({schema}) has messages")

    if want_seq is None:
        check(False, "the run folder has frame dumps with --raw-frames to compare with")
    else:
        t = stamp_of_seq.get(want_seq)
        check(t is not None, f"frame {want_seq} is in the recording")
        if t is not None:
            img = images[t]
            check(img.format == "png", "camera images are PNG")
            got = Image.open(io.BytesIO(img.data)).convert("RGB")
            dumped = Image.open(os.path.join(run, "frames", f"frame_{want_seq:06}_camera.png")).convert("RGB")
            check(
                got.size == dumped.size and got.tobytes() == dumped.tobytes(),
                f"camera image of frame {want_seq} equals frame_{want_seq:06}_camera.png ({got.size[0]}x{got.size[1]})",
            )
            d = depths[t]
            dumped_d = Image.open(os.path.join(run, "frames", f"frame_{want_seq:06}_depth.png"))
            raw = dumped_d.tobytes("raw", "I;16")
            check(
                d.encoding == "16UC1" and (d.width, d.height) == dumped_d.size and bytes(d.data) == raw,
                f"depth image of frame {want_seq} equals frame_{want_seq:06}_depth.png (16-bit mm)",
            )
    if failures:
        print(f"{len(failures)} checks failed", file=sys.stderr)
        return 1
    print("recording agrees with the run folder")
    return 0


if __name__ == "__main__":
    sys.exit(main())
