"""Feature dicts as training batches: join frames, take candidate subsets, group frames into batches."""

from __future__ import annotations

import numpy as np

from grare_sim.errors import InputError

__all__ = ["FEATURE_KEYS", "PER_OBJECT_KEYS", "collate_features", "subset_features", "make_batches"]

#: Keys of the feature dict consumed by :class:`grare_sim.rerank.model.GraReModel`.
#: Per-candidate (first dim K): candidate, local_points, local_valid, local_shell,
#: object_index. Per-object (first dim M): object_patches, object_centers.
FEATURE_KEYS = ("candidate", "local_points", "local_valid", "local_shell", "object_index",
                "object_patches", "object_centers")
PER_OBJECT_KEYS = ("object_patches", "object_centers")


def subset_features(feats: dict, idx) -> dict:
    """Rows ``idx`` of a feature dict (e.g. a training sample of candidates).

    Per-candidate tensors are indexed; only the objects still referenced are
    kept and ``object_index`` is re-packed. Build features on a frame's full
    candidate set first and subset afterwards: the confidence z-score in
    ``candidate`` is a property of the full set.
    """
    import torch

    idx = torch.as_tensor(np.asarray(idx), dtype=torch.long).reshape(-1)
    out = {key: v[idx] for key, v in feats.items() if key not in PER_OBJECT_KEYS}
    if "object_index" in feats:
        oi = out["object_index"]
        used = torch.unique(oi[oi >= 0])
        remap = torch.full((len(feats["object_patches"]) + 1,), -1, dtype=torch.long)
        remap[used] = torch.arange(len(used))
        out["object_index"] = remap[oi]  # -1 -> remap[-1] = -1
        for key in PER_OBJECT_KEYS:
            out[key] = feats[key][used]
    return out


def collate_features(feature_dicts: list[dict]) -> dict:
    """Concatenate feature dicts of several frames into one batch.

    Per-candidate tensors are concatenated along K; per-object tensors along
    M, with ``object_index`` shifted so that it points into the joined
    object tensors. Every dict must have the same keys.
    """
    import torch

    if not feature_dicts:
        raise InputError("collate_features needs at least one feature dict")
    keys = set(feature_dicts[0])
    for d in feature_dicts[1:]:
        if set(d) != keys:
            raise InputError(f"feature dicts have different keys: {sorted(keys)} vs {sorted(d)}")
    out = {}
    for key in keys:
        if key == "object_index":
            parts, offset = [], 0
            for d in feature_dicts:
                idx = d["object_index"]
                parts.append(torch.where(idx >= 0, idx + offset, idx))
                offset += len(d["object_patches"])
            out[key] = torch.cat(parts)
        else:
            out[key] = torch.cat([d[key] for d in feature_dicts])
    return out


def make_batches(sizes, batch_candidates: int, order) -> list[list[int]]:
    """Group frames (in ``order``) into batches of >= ``batch_candidates`` candidates.

    Frames without candidates are left out; the last batch may be smaller.
    """
    batches, cur, n = [], [], 0
    for i in order:
        k = int(sizes[i])
        if k == 0:
            continue
        cur.append(int(i))
        n += k
        if n >= batch_candidates:
            batches.append(cur)
            cur, n = [], 0
    if cur:
        batches.append(cur)
    return batches
