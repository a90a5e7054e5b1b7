"""Skeleton files (``.json``, format "kfstudio-skeleton"): your own joints, by name.

Schema, version 1::

    {"format": "kfstudio-skeleton", "format_version": 1,
     "joints": ["head", "neck", "racket_head", ...],          # names, in array order
     "edges": [["head", "neck"], ...],                         # lines drawn between joints
     "parents": {"head": "neck", "racket_head": "r_wrist"},    # optional: the chain tree
     "upper": ["head", ...], "lower": ["r_hip", ...],          # optional: groups matched apart
     "mirror": {"l_wrist": "r_wrist", ...}}                    # optional: left/right pairs

Defaults: without "parents" the tree follows the edges outwards from the first joint (each
connected part rooted at its first joint); without "upper" and "lower" every joint is in
"upper" and "lower" is empty (match key frames with half "upper" or "whole"); a joint not in
"mirror" is its own mirror image. The person skeleton is ``Skeleton.person()``; a library
and a track store their skeleton inside (docs/library-format.md), so a skeleton file is only
needed to make a library.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

from ..model import Skeleton
from . import safe
from .atomic import write_text_atomic
from .header import check_header

FORMAT, VERSION = "kfstudio-skeleton", 1


class SkeletonFormatError(ValueError):
    """A skeleton file that is not valid; the message says what is wrong."""


def skeleton_to_spec(sk: Skeleton) -> dict:
    n = sk.joints
    return {"format": FORMAT, "format_version": VERSION, "joints": list(n),
            "edges": [[n[a], n[b]] for a, b in sk.edges],
            "parents": {n[j]: n[p] for j, p in enumerate(sk.parents) if p >= 0},
            "upper": [n[j] for j in sk.upper], "lower": [n[j] for j in sk.lower],
            "mirror": {n[j]: n[m] for j, m in enumerate(sk.mirror) if m != j}}


def write_skeleton(path, sk: Skeleton) -> None:
    write_text_atomic(path, json.dumps(skeleton_to_spec(sk), indent=1))


def read_skeleton(path) -> Skeleton:
    doc = safe.read_json_file(path, SkeletonFormatError, limit=safe.MiB)
    check_header(doc, FORMAT, VERSION, str(path), SkeletonFormatError)
    try:
        return skeleton_from_spec(doc)
    except ValueError as exc:
        raise SkeletonFormatError(f"{path}: {exc}") from None


def skeleton_from_spec(doc: dict) -> Skeleton:
    """A Skeleton from the named form above (ValueError says what is wrong, whatever the
    document holds: a field of the wrong type is a ValueError too, never a TypeError)."""
    if not isinstance(doc, dict):
        raise ValueError(f"a skeleton must be a JSON object, got {type(doc).__name__}")
    try:
        return _skeleton_from_spec(doc)
    except (TypeError, AttributeError, KeyError, IndexError) as exc:
        raise ValueError(f"malformed skeleton ({type(exc).__name__}: {exc})") from None


def _skeleton_from_spec(doc: dict) -> Skeleton:
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints or not all(
            isinstance(j, str) and j for j in joints):
        raise ValueError('"joints" must be a non-empty list of names')
    if len(set(joints)) != len(joints):
        raise ValueError(f"joint names must be unique, got {joints}")
    index = {name: i for i, name in enumerate(joints)}

    def ref(name, what: str) -> int:
        if not isinstance(name, str) or name not in index:
            raise ValueError(f"{what} names {name!r}, which is not one of the joints {joints}")
        return index[name]

    edges = doc.get("edges", [])
    if not isinstance(edges, list) or not all(isinstance(e, list) and len(e) == 2
                                              for e in edges):
        raise ValueError('"edges" must be a list of [joint, joint] pairs')
    edge_ids = tuple((ref(a, "an edge"), ref(b, "an edge")) for a, b in edges)
    parents_doc = doc.get("parents")
    if parents_doc is None:
        parents = tree_from_edges(len(joints), edge_ids)
    else:
        if not isinstance(parents_doc, dict):
            raise ValueError('"parents" must map a joint to its parent joint')
        parents = [-1] * len(joints)
        for child, parent in parents_doc.items():
            parents[ref(child, "parents")] = ref(parent, "parents")
        check_tree(parents, joints)
    for key in ("upper", "lower"):
        if not isinstance(doc.get(key, []), list):
            raise ValueError(f'"{key}" must be a list of joint names')
    if not isinstance(doc.get("mirror") or {}, dict):
        raise ValueError('"mirror" must map a joint to its mirror joint')
    upper = [ref(j, '"upper"') for j in doc.get("upper", joints)]
    lower = [ref(j, '"lower"') for j in doc.get("lower", [])]
    mirror = list(range(len(joints)))
    for a, b in (doc.get("mirror") or {}).items():
        i, k = ref(a, '"mirror"'), ref(b, '"mirror"')
        mirror[i], mirror[k] = k, i
    return Skeleton(tuple(joints), edge_ids, tuple(parents), tuple(upper), tuple(lower),
                    tuple(mirror))


def tree_from_edges(n: int, edges) -> list[int]:
    """Parents by breadth-first search along the edges from the first joint of each
    connected part (-1 for its root)."""
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    parents, seen = [-1] * n, [False] * n
    for root in range(n):
        if seen[root]:
            continue
        seen[root] = True
        queue = deque([root])
        while queue:
            j = queue.popleft()
            for k in adj[j]:
                if not seen[k]:
                    seen[k], parents[k] = True, j
                    queue.append(k)
    return parents


def check_tree(parents: list[int], names) -> None:
    for start in range(len(parents)):
        j, steps = start, 0
        while parents[j] >= 0:
            j, steps = parents[j], steps + 1
            if steps > len(parents):
                raise ValueError(f"the parents of {names[start]!r} form a cycle")


def skeleton_file_or_person(path) -> Skeleton:
    return read_skeleton(Path(path)) if path else Skeleton.person()
