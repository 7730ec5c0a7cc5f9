"""Documents for the HTTP tests of a real server: the README's demo robot, the shipped
stabilizer as a multipart upload or as one base64 document, a long exact-mode
request, the stabilizer's example trajectory, and an httpx client for one tenant."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]


STABILIZER = REPO / "geometry" / "data" / "stabilizer"


def stabilizer_trajectory() -> dict:
    """A trajectory of CoGiRo's platform with the stabilizer's three arms turning
    (a new dict each call, so that a test may change its own): three waypoints over
    10 s, each arm a whole turn or less."""
    return {
        "interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
        "waypoints": [
            {"time_s": 0.0, "position": [-1.0, 0.0, 2.0], "angles_deg": [0, 0, -10]},
            {"time_s": 5.0, "position": [0.0, 0.5, 2.2], "angles_deg": [5, 0, 0]},
            {"time_s": 10.0, "position": [1.0, 0.0, 2.0], "angles_deg": [0, 5, 10]},
        ],
        "joint_keyframes": [
            {"time_s": 0.0, "joints": {"spin_x": "0deg", "spin_y": "0deg", "spin_z": "0deg"}},
            {
                "time_s": 10.0,
                "joints": {"spin_x": "360deg", "spin_y": "180deg", "spin_z": "90deg"},
            },
        ],
    }


CORNERS = {
    "front-left": (-1, -1),
    "front-right": (1, -1),
    "back-right": (1, 1),
    "back-left": (-1, 1),
}


DEMO_ROBOT = {  # the README's robot.json, with a default workspace
    "name": "demo",
    "euler": "XYZ",
    "cable_radius_assumed": 0.003,
    "cables": [
        {
            "name": name,
            "base_anchor": [2.0 * sx, 1.5 * sy, 3.0],
            "platform_anchor": [0.2 * sx, 0.15 * sy, 0.1],
        }
        for name, (sx, sy) in CORNERS.items()
    ],
    "default_workspace": {
        "position": {"min": [-0.5, -0.4, 1.0], "max": [0.5, 0.4, 1.6]},
        "orientation": {"min": [-10, -10, -15], "max": [10, 10, 15]},
    },
}


def stabilizer_upload() -> tuple[dict, dict[str, bytes]]:
    """The example stabilizer as a multipart device: document and mesh files."""
    document = json.loads((STABILIZER / "device.json").read_text())
    files = {}
    for link in document["links"]:
        name = link["mesh"].pop("file")
        link["mesh"].update(upload=name, format="stl")
        files[name] = (STABILIZER / name).read_bytes()
    return document, files


def stabilizer_base64() -> dict:
    """The example stabilizer as one JSON document with base64 meshes."""
    import base64

    document = json.loads((STABILIZER / "device.json").read_text())
    for link in document["links"]:
        data = (STABILIZER / link["mesh"].pop("file")).read_bytes()
        link["mesh"].update(data_base64=base64.b64encode(data).decode(), format="stl")
    return document


class Client:
    """httpx against the live server as one tenant."""

    def __init__(self, url: str, key: str | None) -> None:
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self.http = httpx.Client(base_url=url, headers=headers, timeout=60)

    def __getattr__(self, name: str):
        return getattr(self.http, name)

    def upload_device(self, document: dict, files: dict[str, bytes]) -> httpx.Response:
        parts = [("device", (None, json.dumps(document)))]
        parts += [(name, (name, data, "model/stl")) for name, data in files.items()]
        return self.http.post("/v1/devices", files=parts)

    def wait_job(self, job_id: str, until=("succeeded", "failed", "cancelled")) -> dict:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            job = self.http.get(f"/v1/jobs/{job_id}").json()
            if job["status"] in until:
                return job
            time.sleep(0.05)
        raise AssertionError(f"job {job_id} stayed {job['status']}")

    def verification(self, body: dict) -> dict:
        """POST /v1/verifications and, after a 202, wait for the job: the verification."""
        r = self.http.post("/v1/verifications", json=body)
        assert r.status_code in (201, 202), r.text
        if r.status_code == 202:
            assert r.headers["location"] == f"/v1/jobs/{r.json()['job_id']}"
            assert self.wait_job(r.json()["job_id"])["status"] == "succeeded"
            r = self.http.get(f"/v1/verifications/{r.json()['id']}")
        return r.json()


LONG_EXACT = {  # exact-mode clearance to 1 µm on every pair: tens of seconds of work
    "mode": "exact",
    "clearance": True,
    "tolerance_m": 1e-6,
    "exact_max_nodes": 200_000,
    "time_limit_s": 120,
}


def stabilizer() -> dict:
    """The shipped stabilizer as a JSON device document with base64 meshes."""
    device = json.loads((STABILIZER / "device.json").read_text())
    for link in device["links"]:
        data = (STABILIZER / link["mesh"]["file"]).read_bytes()
        link["mesh"] = {
            "data_base64": base64.b64encode(data).decode(),
            "format": "stl",
            "units": "mm",
        }
    return device
