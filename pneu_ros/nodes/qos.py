"""QoS profiles of the pneu topics, in one place so that every node agrees."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# /pneu/design: late joiners must get the current design.
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Commands and pose targets: nothing may be lost or reordered, even at high rates.
COMMANDS = QoSProfile(depth=10000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# State and predictions: the newest sample is what matters.
STATE = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# A client sees a service (or an action's goal service) once its request path is matched; the
# response path is matched separately, and a response sent before that is dropped by the
# middleware ("failed to send response"). Calls wait this long (s) after discovery.
SERVICE_SETTLE_S = 0.5
