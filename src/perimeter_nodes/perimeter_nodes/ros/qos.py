"""Named QoS profiles of the graph.

SENSOR: camera streams, best effort with a small queue (a late frame is worth less than the next
one); `reliable` on request, as replay uses for lossless playback. STREAM: between the nodes,
reliable and transient_local with a short history, so that a reader that matches late (a node
starting or restarting) still gets the last frames instead of missing them. LATCHED: outputs
(polygon, wall points, markers, grid), reliable and transient_local so late subscribers get the
latest.

Every publisher and subscription a GraphNode creates can be overridden from the params file
(rclpy's QoSOverridingOptions): read-only parameters `qos_overrides.<topic>.publisher.<policy>`
and `qos_overrides.<topic>.subscription.<policy>` for the policies of OVERRIDABLE_POLICIES
(reliability: reliable | best_effort, durability: volatile | transient_local, history:
keep_last | keep_all, depth: int), set at node start only.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

OVERRIDABLE_POLICIES = (QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY, QoSPolicyKind.HISTORY,
                        QoSPolicyKind.DEPTH)


def sensor_qos(reliability: str = 'best_effort', depth: int = 5) -> QoSProfile:
    if reliability not in ('best_effort', 'reliable'):
        raise ValueError(f"sensor QoS reliability must be best_effort or reliable, got '{reliability}'")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def stream_qos(depth: int = 10) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def latched_qos(depth: int = 1) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)



def overridable() -> QoSOverridingOptions:
    """Options that expose OVERRIDABLE_POLICIES of one publisher or subscription as parameters."""
    return QoSOverridingOptions(OVERRIDABLE_POLICIES)


ROOMS_HISTORY = 64        # rooms a late subscriber of /perimeter/rooms (one message per room) receives
