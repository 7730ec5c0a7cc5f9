"""`cablespan.client.Client` following stored verifications as jobs on a real uvicorn:
a 202 job followed to its end, a cancel, Ctrl-C while following, and the stored
verification's HTML report."""

from __future__ import annotations

import pytest
from cablespan.geometry.errors import Cancelled
from cablespan.service.report.html import embedded_json
from support.live_server import LiveServer

from cablespan.client import Client, device_document

pytestmark = pytest.mark.service


@pytest.fixture(scope="module")
def queued_server(tmp_path_factory):
    """A server that never waits inline: every verification answers 202 with a job."""
    env = {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path_factory.mktemp("jobs-data")),
        "CABLESPAN_INLINE_WAIT_S": "0",
    }
    with LiveServer(env=env) as url:
        yield url


LONG = {
    "mode": "exact",
    "clearance": True,
    "tolerance_m": 1e-8,  # never closes: runs until its time limit unless cancelled
    "time_limit_s": 60.0,
}


def test_a_202_job_is_followed_to_its_end(queued_server) -> None:
    with Client(queued_server, progress=False) as api:
        response = api.request(
            "POST", "/v1/verifications", json={"devices": [device_document()], "mode": "exact"}
        )
        assert response.status_code == 202
        assert response.headers["Location"].startswith("/v1/jobs/job_")
        result = api.create_verification(devices=[device_document()], mode="exact")
        assert result.status == "succeeded" and result.id.startswith("ver_")
        assert result.report["summary"]["verdicts"] == {"collision": 1, "clear": 23, "undecided": 0}
        job = api.job(result.job_id)
        assert job.status == "succeeded" and job.verification_id == result.id
        page = api.verification_html(result.id)
    assert embedded_json(page, "report-data")["results"] == result.report["results"]
    scene = embedded_json(page, "scene-data")
    assert sum(i["kind"] == "span" for i in scene["items"]) == 8


def test_a_job_is_cancelled(queued_server) -> None:
    with Client(queued_server, progress=False) as api:
        started = api.create_verification(wait=False, devices=[device_document()], **LONG)
        assert started.status in ("queued", "running") and started.job_id
        api.cancel_job(started.job_id)
        with pytest.raises(Cancelled):
            api.wait_job(started.job_id)
        assert api.job(started.job_id).status == "cancelled"  # not failed by its time limit


def test_ctrl_c_while_following_cancels_the_job(queued_server) -> None:
    def interrupt(_seconds: float) -> None:
        raise KeyboardInterrupt

    with Client(queued_server, progress=False, sleep=interrupt) as api:
        started = api.create_verification(wait=False, devices=[device_document()], **LONG)
        with pytest.raises(KeyboardInterrupt):
            api.wait_job(started.job_id)
    with Client(queued_server, progress=False) as api, pytest.raises(Cancelled):
        api.wait_job(started.job_id)
