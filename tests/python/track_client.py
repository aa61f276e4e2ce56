#!/usr/bin/env python3
"""A tiltfuse consumer that is not Rust: subscribes to a fusion center's JSON track and status
over Zenoh (eclipse-zenoh, pinned in scripts/setup.sh) and writes what it decoded.

    track_client.py --connect tcp/127.0.0.1:7447 --schema protocol/schemas/track.json \
        --out tracks.jsonl [--site default] [--seconds 60]

Each received track sample must carry the encoding `application/json` and be one JSON object
with the required fields of the published schema, arrays of the schema's lengths and numbers
(or null for a non-finite one) in them; it is written as one line of `--out`. Status
samples are counted. It prints `ready` on stdout once subscribed (the test waits for it),
stops after `--seconds` or on SIGTERM/SIGINT, and exits non-zero when a sample did not decode.
"""
import argparse
import json
import signal
import sys
import threading

import zenoh



def checker(schema):
    """A function that raises ValueError when an object does not follow the track schema."""
    required = schema["required"]
    props = schema["properties"]

    def check(obj):
        if not isinstance(obj, dict):
            raise ValueError(f"not an object: {obj!r}")
        missing = [k for k in required if k not in obj]
        if missing:
            raise ValueError(f"missing {missing}")
        for key, spec in props.items():
            value = obj.get(key)
            if spec.get("type") == "array":
                if not isinstance(value, list) or len(value) != spec["minItems"]:
                    raise ValueError(f"{key}: {value!r} is not {spec['minItems']} items")
                if any(v is not None and not isinstance(v, (int, float)) for v in value):
                    raise ValueError(f"{key}: non-numbers in {value!r}")
            elif spec.get("type") == "integer" and not isinstance(value, int):
                raise ValueError(f"{key}: {value!r} is not an integer")

    return check


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--site", default="default")
    ap.add_argument("--out", required=True)
    ap.add_argument("--schema", required=True)
    ap.add_argument("--seconds", type=float, default=120.0)
    args = ap.parse_args()

    with open(args.schema, encoding="utf-8") as f:
        check = checker(json.load(f))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    lock = threading.Lock()
    errors = []
    counts = {"track": 0, "status": 0}
    out = open(args.out, "w", encoding="utf-8")

    def on_track(sample):
        try:
            enc = str(sample.encoding)
            if enc != "application/json":
                raise ValueError(f"track encoding {enc!r}")
            obj = json.loads(sample.payload.to_string())
            check(obj)
            with lock:
                out.write(json.dumps(obj) + "\n")
                counts["track"] += 1
        except Exception as e:  # noqa: BLE001 - every failure is reported
            with lock:
                errors.append(str(e))

    def on_status(sample):
        try:
            if str(sample.encoding) != "application/json":
                raise ValueError(f"status encoding {sample.encoding}")
            obj = json.loads(sample.payload.to_string())
            if "cameras" not in obj:
                raise ValueError(f"status object without cameras: {obj}")
            with lock:
                counts["status"] += 1
        except Exception as e:  # noqa: BLE001
            with lock:
                errors.append(str(e))

    with zenoh.open(conf) as session:
        subs = [
            session.declare_subscriber(f"tiltfuse/{args.site}/track/json", on_track),
            session.declare_subscriber(f"tiltfuse/{args.site}/status/*/json", on_status),
        ]
        print("ready", flush=True)
        stop.wait(args.seconds)
        for s in subs:
            s.undeclare()
    out.close()
    print(json.dumps({"tracks": counts["track"], "status": counts["status"], "errors": errors[:5]}),
          flush=True)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
