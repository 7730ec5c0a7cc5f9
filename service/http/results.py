"""The response models of ``POST /v1/verify`` and the verifications: the verify JSON
of `cablespan.service.usecases.verification_report`, identical to ``cablespan verify
--json``, in span mode (`VerifyResponse`) and exact mode (`ExactVerifyResponse`).

They forbid unknown keys so that a test can check the reports against them and catch
drift.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, RootModel

Vector3 = list[float]
_VECTOR3 = {"min_length": 3, "max_length": 3}

# ---------------------------------------------------------------- POST /v1/verify


class AdmissibleRange(BaseModel):
    model_config = ConfigDict(extra="forbid")

    lower_m: float = Field(description="Range start: radians (revolute) or metres (prismatic).")
    upper_m: float = Field(description="Range end: radians (revolute) or metres (prismatic).")
    lower_deg: float
    upper_deg: float
    status: Literal["clear", "collision", "undecided"] = Field(
        description="clear: certified clear of every cable at every pose, other joints "
        "over their full ranges; collision: a witnessed collision in the range."
    )
    cables: list[str] = Field(description="Cables with a witnessed collision in the range.")
    witnesses: list[dict[str, Any]] = Field(description="One witness pose per cable.")


class PavingBoxOut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    position_min_m: Vector3 = Field(**_VECTOR3)
    position_max_m: Vector3 = Field(**_VECTOR3)
    angles_min_deg: Vector3 = Field(**_VECTOR3)
    angles_max_deg: Vector3 = Field(**_VECTOR3)
    status: Literal["clear", "collision", "undecided"] = Field(
        description="clear: certified for every pose of the box and every configuration; "
        "collision: `witness` is a pose inside the box where the cable meets the link."
    )
    witness: dict[str, Any] | None = Field(description="A collision box's witness, else null.")


class PavingOut(BaseModel):
    """The certified paving of the workspace for one (cable, link) pair."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    complete: bool = Field(
        description="Every box is clear or within the resolution (no budget cut it short)."
    )
    time_limited: bool = Field(
        description="The wall-clock safety cap (time_limit_s) cut a decision or a split: "
        "only then may the result differ from one machine or load to another."
    )
    fractions: dict[Literal["clear", "collision", "undecided"], float] = Field(
        description="Share of the workspace's measure (metres × radians) in each status."
    )
    boxes: list[PavingBoxOut]


class AdmissibleJoint(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: str
    link: str
    joint: str
    kind: Literal["revolute", "prismatic"]
    cells: int = Field(description="Exact decisions made.")
    time_limited: bool = Field(
        description="The wall-clock safety cap (time_limit_s) cut a decision or a split: "
        "only then may the result differ from one machine or load to another."
    )
    ranges: list[AdmissibleRange] = Field(description="Covering the joint's whole range.")


class VerifyResult(BaseModel):
    """Certified minimum distance between one cable span and one link over the sweep."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    verdict: Literal["clear", "contact", "undecided", "uncertified"] = Field(
        description="clear: lower > margin; contact: upper <= margin; undecided: budget "
        "spent; uncertified: lower > margin against sampled spans (method 'sampled'), "
        "which do not hold every cable position: no guarantee."
    )
    lower_m: float
    upper_m: float
    margin_m: float = Field(description="Cable radius plus the safety margin.")
    witness: dict[str, float] = Field(
        description="Configuration attaining upper_m: radians (revolute), metres "
        "(prismatic) or the keyframe parameter s."
    )
    nearest_span: Vector3 | None = Field(
        description="Platform frame, metres; null when it does not re-check.", **_VECTOR3
    )
    nearest_link: Vector3 | None = Field(
        description="Platform frame, metres: a point of the link at `witness`; null when "
        "it does not re-check.",
        **_VECTOR3,
    )
    interval_closed: bool = Field(
        description="upper_m − lower_m <= tolerance_m: false when the budget or the "
        "early stop left the interval wider than the tolerance."
    )
    nodes: int
    queries: int
    stop_reason: Literal["decided", "nodes", "exhausted", "time"] = Field(
        description="Why the pair's search stopped: the verdict settled, its node budget "
        "(max_nodes: a count of work, the same on any machine), nothing left to split, "
        "or the wall-clock safety cap time_limit_s (the result may then depend on the "
        "machine's load)."
    )


class WorstPair(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    lower_m: float
    upper_m: float


class MinimumClearance(BaseModel):
    """The true minimum distance over all pairs, independent of the margin."""

    model_config = ConfigDict(extra="forbid")

    lower_m: float = Field(description="Smallest lower_m: a certified lower bound.")
    upper_m: float = Field(description="Smallest upper_m: attained at `witness`.")
    device: str
    cable: str
    link: str
    witness: dict[str, Any] = Field(description="The witness of the pair attaining upper_m.")


class VerifySummary(BaseModel):
    model_config = ConfigDict(extra="forbid")

    worst: WorstPair = Field(description="Smallest lower_m − margin_m.")
    clearance: MinimumClearance
    intervals_not_closed: int = Field(description="Results whose interval_closed is false.")
    min_clearance_m: float = Field(description="Smallest lower_m over all results.")
    widest_undecided_m: float = Field(
        description="Widest upper_m − lower_m of an undecided pair (0: none undecided): "
        "each undecided pair's true clearance lies in its interval, around its margin."
    )
    time_limited: bool = Field(
        description="The wall-clock safety cap (time_limit_s) cut a pair, an admissible "
        "range or a paving (stop_reason 'time'): only then may the result differ from "
        "one machine, load or worker count to another."
    )
    unreached_pairs: int = Field(
        description="Pairs whose search the request's time cap (time_limit_s, the whole "
        "request) left unstarted: reported with stop_reason 'time', no node and the "
        "interval [0 (or span mode's lower bound), the distance at the workspace "
        "centre]; 0 unless time_limited."
    )
    verdicts: dict[Literal["clear", "contact", "undecided", "uncertified"], int]


class VerifyTiming(BaseModel):
    model_config = ConfigDict(extra="forbid")

    spans_s: float
    verify_s: float
    total_s: float


class VerifyResponse(BaseModel):
    """The verify JSON, identical in shape to ``cablespan verify --json``."""

    model_config = ConfigDict(extra="forbid")

    results: list[VerifyResult] = Field(description="Device-major, then cable, then link.")
    summary: VerifySummary
    notes: list[str] = Field(
        description="What the import decided (e.g. a URDF link verified with its visual "
        "geometry for lack of collision geometry)."
    )
    admissible: list[AdmissibleJoint] | None = Field(
        None, description="With `admissible`: the admissible joint ranges."
    )
    paving: list[PavingOut] | None = Field(
        None, description="With `paving`: the workspace paving of each colliding pair."
    )
    timing: VerifyTiming
    queries: int = Field(description="Distance queries made.")


class ExactWitness(BaseModel):
    """The pose and configuration attaining upper_m: re-evaluating the cable
    b_i → R(θ)ᵀ(a_i − p) and the link there gives distance_m."""

    model_config = ConfigDict(extra="forbid")

    position_m: Vector3 = Field(description="Platform position p, base frame.", **_VECTOR3)
    angles_deg: Vector3 = Field(description="Euler angles, degrees.", **_VECTOR3)
    angles_rad: Vector3 = Field(description="The same angles, radians.", **_VECTOR3)
    config: dict[str, float] = Field(
        description="Configuration: radians (revolute), metres (prismatic) or the "
        "keyframe parameter s."
    )
    distance_m: float = Field(description="Exact distance between cable axis and link mesh.")
    cable_point_platform: Vector3 = Field(description="Nearest cable point.", **_VECTOR3)
    link_point_platform: Vector3 = Field(description="Nearest link point.", **_VECTOR3)
    cable_point_base: Vector3 = Field(description="Nearest cable point, p + R·x.", **_VECTOR3)
    link_point_base: Vector3 = Field(description="Nearest link point, p + R·x.", **_VECTOR3)


class Penetration(BaseModel):
    model_config = ConfigDict(extra="forbid")

    depth_m: float = Field(description="Shortest translation of the cable segment off the hull.")
    direction: Vector3 = Field(description="Unit direction of that translation.", **_VECTOR3)
    clear_by_m: float = Field(description="depth_m + margin_m: the move that clears the margin.")


class ExactVerifyResult(BaseModel):
    """Exact verdict of one (cable, link) pair over the whole workspace and sweep."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    verdict: Literal["collision", "clear", "undecided"] = Field(
        description="collision: upper <= margin (a real contact at `witness`); clear: "
        "lower > margin (never wrong); undecided: the budget was spent with the "
        "certified interval [lower_m, upper_m] still straddling margin_m."
    )
    lower_m: float = Field(description="Certified lower bound of the true minimum distance.")
    upper_m: float = Field(description="Attained at `witness`: an upper bound.")
    margin_m: float = Field(description="Cable radius plus the safety margin.")
    span_verdict: Literal["clear", "contact", "undecided", "uncertified"]
    span_lower_m: float
    witness: ExactWitness
    interval_closed: bool = Field(description="upper_m − lower_m <= tolerance_m.")
    penetration: Penetration | None = Field(
        description="For a collision: the shortest move of the cable that clears the "
        "link's hull at the witness (docs/designer.md §3); null otherwise."
    )
    nodes: int = Field(description="Branch-and-bound nodes (0: span mode decided).")
    closed: bool = Field(description="Whether upper_m − lower_m <= the tolerance.")
    interval_status: Literal["closed", "open"] = Field(
        description="closed, or open: the pair's budget ran out before the interval "
        "reached the tolerance."
    )
    stop_reason: Literal["decided", "closed", "span", "nodes", "time", "exhausted"] = Field(
        description="Why the pair's search stopped: the verdict settled, the interval "
        "closed (clearance), span mode decided, its node budget (a count of work, the "
        "same on any machine), the wall-clock safety cap (time_limit_s: the result may "
        "then depend on the machine's load), nothing left to split."
    )
    witness_kind: Literal["collision", "closest_found"] = Field(
        description="collision: the cable comes within the margin at `witness`; "
        "closest_found: the closest pose and configuration found (the upper bound's)."
    )


class ExactVerifySummary(BaseModel):
    model_config = ConfigDict(extra="forbid")

    worst: WorstPair = Field(description="Smallest lower_m − margin_m.")
    clearance: MinimumClearance
    intervals_not_closed: int = Field(description="Results whose interval_closed is false.")
    min_clearance_m: float = Field(description="Smallest lower_m over all results.")
    widest_undecided_m: float = Field(
        description="Widest upper_m − lower_m of an undecided pair (0: none undecided): "
        "each undecided pair's true clearance lies in its interval, around its margin."
    )
    time_limited: bool = Field(
        description="The wall-clock safety cap (time_limit_s) cut a pair, an admissible "
        "range or a paving (stop_reason 'time'): only then may the result differ from "
        "one machine, load or worker count to another."
    )
    unreached_pairs: int = Field(
        description="Pairs whose search the request's time cap (time_limit_s, the whole "
        "request) left unstarted: reported with stop_reason 'time', no node and the "
        "interval [0 (or span mode's lower bound), the distance at the workspace "
        "centre]; 0 unless time_limited."
    )
    verdicts: dict[Literal["collision", "clear", "undecided"], int]


class ExactVerifyResponse(BaseModel):
    """The verify JSON in exact mode, identical to ``cablespan verify --mode exact --json``."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["exact"]
    clearance: bool
    results: list[ExactVerifyResult] = Field(description="Device-major, then cable, then link.")
    summary: ExactVerifySummary
    notes: list[str] = Field(description="What the import decided.")
    admissible: list[AdmissibleJoint] | None = Field(
        None, description="With `admissible`: the admissible joint ranges."
    )
    paving: list[PavingOut] | None = Field(
        None, description="With `paving`: the workspace paving of each colliding pair."
    )
    timing: VerifyTiming
    nodes: int = Field(description="Branch-and-bound nodes, all pairs.")


class VerifyOutput(RootModel[VerifyResponse | ExactVerifyResponse]):
    """``POST /v1/verify``'s body: a VerifyResponse in span mode, an
    ExactVerifyResponse (``mode: "exact"``) in exact mode."""
