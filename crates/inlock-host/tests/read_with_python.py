"""Independent check of an InLock recording with the Python `mcap` package and
`mcap-ros2-support`: prints a JSON summary the Rust test compares with its own view.

Usage: python read_with_python.py REC.mcap
"""

import hashlib
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path: str) -> None:
    counts = {}
    raw = hashlib.sha256()
    raw_hex = []
    poses = []
    gt_poses = []
    json_ok = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        attachments = sorted(a.name for a in reader.iter_attachments())
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/inlock/pose"]
        ):
            poses.append(
                {
                    "schema": schema.name,
                    "frame_id": decoded.header.frame_id,
                    "sec": decoded.header.stamp.sec,
                    "nanosec": decoded.header.stamp.nanosec,
                    "position": [
                        decoded.pose.pose.position.x,
                        decoded.pose.pose.position.y,
                        decoded.pose.pose.position.z,
                    ],
                    "orientation_xyzw": [
                        decoded.pose.pose.orientation.x,
                        decoded.pose.pose.orientation.y,
                        decoded.pose.pose.orientation.z,
                        decoded.pose.pose.orientation.w,
                    ],
                    "covariance": list(decoded.pose.covariance),
                }
            )
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/inlock/ground_truth/pose"]
        ):
            p = decoded.pose
            gt_poses.append(
                {
                    "schema": schema.name,
                    "frame_id": decoded.header.frame_id,
                    "position": [p.position.x, p.position.y, p.position.z],
                    "orientation_xyzw": [
                        p.orientation.x,
                        p.orientation.y,
                        p.orientation.z,
                        p.orientation.w,
                    ],
                }
            )
        f.seek(0)
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/inlock/raw":
                raw.update(message.data)
                raw_hex.append(message.data.hex())
            elif channel.message_encoding == "json":
                json.loads(message.data)
                json_ok += 1
    print(
        json.dumps(
            {
                "profile": header.profile,
                "counts": counts,
                "raw_sha256": raw.hexdigest(),
                "raw_hex": raw_hex,
                "poses": poses,
                "gt_poses": gt_poses,
                "json_messages": json_ok,
                "attachments": attachments,
                "metadata": metadata,
                "has_summary": summary is not None,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
