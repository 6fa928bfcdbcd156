"""The event log of a thrombus, recorded inside the compiled loop at the step it happens.

Two kinds of event, each a row [step, t, kind, count, x, y] (count platelets, centroid x, y):

- ``adhesion``: resting platelets caught by the injury in that step (activated and adhered,
  ``State.hops`` = 0, having been resting the step before);
- ``embolisation``: platelets of the thrombus (linked to the injury for ``Platelets.persist``,
  ``observables``) that are no longer linked: a piece broke off (or left the vessel).

A piece that breaks off is seen as unlinked within ``platelets.LINK_CAP`` steps, its
platelets over a few consecutive steps (the far ones first); ``merged`` joins the rows of
one piece into one event. The rows of a chunk of steps are kept in a buffer of fixed size;
one that fills up is re-run with a larger buffer (``simulation``), so no event is lost.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from sphjax.physics.platelets import LINK_CAP
from sphjax.state import FLUID, State

Array = jnp.ndarray
ADHESION, EMBOLISATION = 0, 1
KINDS = {ADHESION: "adhesion", EMBOLISATION: "embolisation"}
CAPACITY = 1024  # rows of a buffer at first


class Events(NamedTuple):
    rows: Array  # (E, 6) [step, t, kind, count, x, y]
    n: Array  # () int32: rows recorded since the buffer was emptied (beyond E: lost, re-run)


def empty(capacity: int = CAPACITY, dtype=jnp.float64) -> Events:
    return Events(jnp.zeros((capacity, 6), dtype), jnp.zeros((), jnp.int32))


def grown(log: Events) -> Events:
    """The same rows in a buffer twice the size."""
    rows = (
        jnp.zeros((2 * log.rows.shape[0], 6), log.rows.dtype).at[: log.rows.shape[0]].set(log.rows)
    )
    return Events(rows, log.n)


def in_thrombus(state: State, persist: float) -> Array:
    """(N,) the platelets linked to the injury for at least ``persist`` seconds."""
    linked = state.platelet & (state.kind == FLUID) & (state.hops < LINK_CAP)
    return linked & (state.t - state.linked_since >= persist)


def record(events: Events, before: State, after: State, persist: float) -> Events:
    """The buffer with the adhesions and embolisations of the step ``before`` -> ``after``."""
    caught = (after.hops == 0) & (before.activation < 0.5) & after.platelet
    lost = in_thrombus(before, persist) & ~(after.platelet & (after.hops < LINK_CAP))
    for kind, mask, x in ((ADHESION, caught, after.x), (EMBOLISATION, lost, before.x)):
        count = jnp.sum(mask)
        centre = jnp.sum(jnp.where(mask[:, None], x, 0.0), 0) / jnp.maximum(count, 1)
        row = jnp.stack(
            [after.step.astype(x.dtype), after.t, jnp.asarray(kind, x.dtype), count, *centre]
        )
        slot = jnp.where(count > 0, events.n, events.rows.shape[0])
        rows = events.rows.at[slot].set(row.astype(events.rows.dtype), mode="drop")
        events = Events(rows, events.n + (count > 0))
    return events


def overflowed(events: Events) -> bool:
    return int(events.n) > events.rows.shape[0]


def rows(events: Events) -> list[dict]:
    """The recorded rows as dicts (host side)."""
    data = np.asarray(events.rows)[: int(events.n)]
    return [
        {
            "step": int(r[0]),
            "t": float(r[1]),
            "kind": KINDS[int(r[2])],
            "count": int(r[3]),
            "x": float(r[4]),
            "y": float(r[5]),
        }
        for r in data
    ]


def merged(log: list[dict], window: int = 2 * LINK_CAP) -> list[dict]:
    """Embolisation rows less than ``window`` steps apart joined into one event (the first
    row's step and time, the total count, the count-weighted centroid); adhesions as they are."""
    out: list[dict] = []
    last: dict | None = None
    for row in sorted(log, key=lambda r: (r["step"], r["kind"])):
        if row["kind"] == KINDS[EMBOLISATION] and last and row["step"] - last["_end"] < window:
            total = last["count"] + row["count"]
            for k in ("x", "y"):
                last[k] = (last[k] * last["count"] + row[k] * row["count"]) / total
            last["count"], last["_end"] = total, row["step"]
            continue
        item = dict(row, _end=row["step"])
        out.append(item)
        if row["kind"] == KINDS[EMBOLISATION]:
            last = item
    return [{k: v for k, v in e.items() if k != "_end"} for e in out]
