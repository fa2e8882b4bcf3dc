"""What the latency peers (latency_peer.py, zenoh_latency_peer.py) share:
percentiles, and the split of each sample at the node's step boundary."""


def summary(values, prefix=""):
    """min/p50/p99/max (ms) of `values`, keys prefixed (e.g. "in_": the
    peer's write to the node's publication of the state reflecting it,
    "out_": that publication to the peer's receipt, "wait_": see
    `boundary_split`)."""
    v, n = sorted(values), len(values)
    return {f"{prefix}min_ms": v[0] if n else None, f"{prefix}p50_ms": v[n // 2] if n else None,
            f"{prefix}p99_ms": v[min(n - 1, int(n * 0.99))] if n else None, f"{prefix}max_ms": v[-1] if n else None}


def boundary_split(rows, step_ms=1.0):
    """Where the time goes, by each state's stamp (the deadline of the step
    that applied the airspeed; stamps lie on the node's step grid): the wait
    from the send to the next step boundary (uniform over one step, a floor
    no transport can beat), the share of airspeeds that missed it (they
    reached the node after that boundary: the inbound hop), and the time from
    the step's deadline to the peer's receipt (the step, the node's I/O
    thread, the outbound hop). `rows`: dicts with `sent_ns`, `stamp_ns` and
    `received_ns`, ns since the Unix epoch."""
    step_ns = int(round(step_ms * 1e6))
    waits, after, missed = [], [], 0
    if rows:
        phase = rows[0]["stamp_ns"] % step_ns
        for r in rows:
            first = r["sent_ns"] + (phase - r["sent_ns"]) % step_ns
            waits.append((first - r["sent_ns"]) / 1e6)
            missed += (r["stamp_ns"] - first) > step_ns // 2
            after.append((r["received_ns"] - r["stamp_ns"]) / 1e6)
    return {**summary(waits, "wait_"), "missed_boundary_fraction": missed / len(rows) if rows else None, **summary(after, "after_step_")}
