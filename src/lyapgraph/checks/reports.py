"""The audit's and the verifier's results as the figures and tables read them: typed values.

``audit.json`` (:func:`lyapgraph.checks.audit.audit`) and ``verify.json``
(:func:`lyapgraph.kit.workflows.verify_build`) are JSON objects of a summary and one row per
node, edge and query. The values here hold the fields that the report's figures, tables and
notebooks read, typed; :mod:`lyapgraph.kit.results` validates a stored file and builds them
(``load_audit``, ``load_verify``), so nothing above it parses those files.

Each summary also keeps the object it was built from (``stored``, every key in the order the
file holds them): the results snapshot (``data/results.json``) quotes summaries whole, and
does so byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping


@dataclass(frozen=True)
class AuditSummary:
    """An audit's counts and shares over a whole build (the summary of audit.json)."""

    nodes: int
    ball_pass: float | None             # mean over nodes of the ball rollouts' pass share
    ball_nodes_all_pass: int            # nodes whose every ball rollout passed
    ball_rollouts: int                  # ball rollouts pooled over the nodes (0: none)
    ball_passed: int
    ball_pass_lower95: float | None     # one-sided 95% lower bound of the pooled share
    sublevel_pass: float | None         # the same for the sublevel set {V < c}
    sublevel_nodes_all_pass: int
    sublevel_rollouts: int
    sublevel_passed: int
    sublevel_pass_lower95: float | None
    edges: int
    edges_verified: int                 # edges whose every rollout passed
    queries: int
    queries_reached: int
    random_starts: int
    random_reached: int
    collisions: int
    ellipsoid_pass: float | None = None     # the same for the trusted proved ellipses (none:
    ellipsoid_nodes_all_pass: int = 0       # the build trusts its proved balls only)
    ellipsoid_rollouts: int = 0
    ellipsoid_passed: int = 0
    ellipsoid_pass_lower95: float | None = None
    stored: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """The summary as audit.json holds it (for the results snapshot)."""


@dataclass(frozen=True)
class AuditNode:
    """One node's row of the audit: what the audit figure draws."""

    id: int
    ball_seconds: tuple[float, ...]     # per ball rollout: seconds to come within tol (-1: never)


@dataclass(frozen=True)
class AuditReport:
    """audit.json: the summary and the node rows."""

    summary: AuditSummary
    nodes: tuple[AuditNode, ...]


@dataclass(frozen=True)
class VerifySummary:
    """The verifier's counts and medians over a whole build (the summary of verify.json)."""

    nodes: int
    nodes_proved: int                   # certificate proved and step bound within budget
    nodes_neural_proved: int            # proved by the paper's V alone
    nodes_linked: int
    edges: int
    edges_proved: int
    queries: int
    queries_proved: int
    claims_proved: int                  # the paper's sampled ball, checked as a proof
    claims_refuted: int
    claims_undecided: int
    r_in_median: float                  # median proved inscribed radius (proved nodes)
    r_in_neural_median: float
    eta_median: float                   # median sampled radius eta
    delta_proved_median: float          # median disturbance bound proved
    node_seconds_median: float          # CPU seconds a node's proof took
    node_seconds_max: float
    steps_max: int | None = None        # the largest proved step bound (None: not recorded)
    nodes_certified: int | None = None
    goal_hops: int | None = None
    goal_hops_proved: int | None = None
    stored: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """The summary as verify.json holds it (for the results snapshot)."""


@dataclass(frozen=True)
class NeuralCertificate:
    """The paper's V proved on its sublevel set {V < c}."""

    proved: bool
    c: float                            # the proved level
    r_in: float


@dataclass(frozen=True)
class QuadraticCertificate:
    """The quadratic funnel E = {(x - center)^T P (x - center) < g} proved about the
    switching centre."""

    proved: bool
    g: float
    center: tuple[float, ...] | None    # (n,); None where no funnel was fitted
    P: tuple[tuple[float, ...], ...] | None   # (n, n)


@dataclass(frozen=True)
class NodeProof:
    """One node's row of verify.json."""

    id: int
    eta: float                          # the sampled ball's radius
    r_in: float                         # the proved set's inscribed radius
    proved: bool
    neural: NeuralCertificate
    quadratic: QuadraticCertificate
    cells: Any = None                   # the basin proof's proved cells (a CellSet), if any


@dataclass(frozen=True)
class QueryProof:
    """One query's row of verify.json: its planned node path and whether it is proved."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    path: tuple[int, ...]               # empty where the query could not be planned
    proved: bool


@dataclass(frozen=True)
class VerifyReport:
    """verify.json: the summary, the node rows and the query rows."""

    summary: VerifySummary
    nodes: tuple[NodeProof, ...]
    queries: tuple[QueryProof, ...]
