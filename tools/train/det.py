"""SSD box coding, matching, loss, post-processing and VOC-style evaluation.

Decoding and post-processing follow CONTRACT.md (variances 0.1 / 0.2, softmax,
per-class score threshold, class-wise NMS at IoU 0.45, at most 100
detections); the evaluation follows sim/src/metrics/detection.rs (continuous
IoU, a hit needs IoU > 0.5, VOC all-point AP, P/R/F1 at a score threshold).
"""
import numpy as np

try:
    import torch
    import torch.nn.functional as F
except ImportError:  # decoding, NMS and evaluation (numpy) run without torch: frame_scores.py
    torch = F = None

VAR_XY, VAR_WH = 0.1, 0.2
NMS_IOU = 0.45
MAX_DETS = 100


def cxcywh_to_xyxy(b):
    return torch.stack([b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2], 1)


def box_iou(a, b):
    """a [N,4], b [M,4] xyxy -> [N,M] (continuous, no +1)."""
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = (rb - lt).clamp(min=0)
    inter = wh[..., 0] * wh[..., 1]
    aa = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    bb = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / (aa[:, None] + bb[None] - inter).clamp(min=1e-9)


def anchor_centres(level):
    """One anchor level's centres (cx, cy) per position in CONTRACT.md's order:
    rows, columns, then (with `subpixel` n) n x n sub-positions row-major."""
    s, n = level["stride"], level.get("subpixel", 1)
    return [((x + (sx + 0.5) / n) * s, (y + (sy + 0.5) / n) * s)
            for y in range(level["fm_h"]) for x in range(level["fm_w"]) for sy in range(n) for sx in range(n)]


def anchor_boxes_np(levels):
    """[A, 4] float64 (cx, cy, w, h) in CONTRACT.md's order (level, row, column, sub-position, size)."""
    return np.array([(cx, cy, w, h) for lv in levels for cx, cy in anchor_centres(lv) for w, h in lv["sizes"]],
                    np.float64).reshape(-1, 4)


def encode(gt_xyxy, anchors):
    gcx = (gt_xyxy[:, 0] + gt_xyxy[:, 2]) / 2
    gcy = (gt_xyxy[:, 1] + gt_xyxy[:, 3]) / 2
    gw = (gt_xyxy[:, 2] - gt_xyxy[:, 0]).clamp(min=0.5)
    gh = (gt_xyxy[:, 3] - gt_xyxy[:, 1]).clamp(min=0.5)
    return torch.stack([(gcx - anchors[:, 0]) / (VAR_XY * anchors[:, 2]),
                        (gcy - anchors[:, 1]) / (VAR_XY * anchors[:, 3]),
                        torch.log(gw / anchors[:, 2]) / VAR_WH,
                        torch.log(gh / anchors[:, 3]) / VAR_WH], 1)


def decode_np(deltas, anchors):
    """deltas [A,4], anchors [A,4] cxcywh (numpy) -> xyxy [A,4]."""
    cx = anchors[:, 0] + deltas[:, 0] * VAR_XY * anchors[:, 2]
    cy = anchors[:, 1] + deltas[:, 1] * VAR_XY * anchors[:, 3]
    w = anchors[:, 2] * np.exp(np.minimum(deltas[:, 2] * VAR_WH, 8.0))
    h = anchors[:, 3] * np.exp(np.minimum(deltas[:, 3] * VAR_WH, 8.0))
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)


def match(anchors_cxcywh, anchors_xyxy, gts, pos_iou=0.5, ignore_iou=0.4):
    """Standard SSD matching for a batch.

    gts: list of float tensors [k,5] (x0,y0,x1,y1,class index).
    Returns labels [B,A] (0 background, c+1 object, -1 ignored: IoU in
    [ignore_iou, pos_iou) -- neither positive nor a negative to mine) and
    regression targets [B,A,4].
    """
    B, A = len(gts), anchors_xyxy.shape[0]
    labels = torch.zeros(B, A, dtype=torch.long)
    targets = torch.zeros(B, A, 4)
    for i, g in enumerate(gts):
        if len(g) == 0:
            continue
        iou = box_iou(anchors_xyxy, g[:, :4])  # [A,k]
        best_iou, best_gt = iou.max(1)
        best_anchor = iou.argmax(0)  # best anchor per GT
        best_gt[best_anchor] = torch.arange(len(g))
        best_iou[best_anchor] = 2.0
        lab = g[best_gt, 4].long() + 1
        lab[best_iou < pos_iou] = 0
        lab[(best_iou >= ignore_iou) & (best_iou < pos_iou)] = -1
        labels[i] = lab
        targets[i] = encode(g[best_gt, :4], anchors_cxcywh)
    return labels, targets


def ssd_loss(cls_logits, box_deltas, labels, targets, neg_ratio=3, min_neg_per_image=8):
    """Softmax CE with hard-negative mining (3:1, mined over the batch so frames
    without objects still teach background) + smooth-L1 on positives; both / #positives."""
    B, A, C1 = cls_logits.shape
    pos = labels > 0
    npos = int(pos.sum())
    logp = F.log_softmax(cls_logits, -1)
    bg_loss = -logp[..., 0]
    neg_cand = labels == 0
    mined = bg_loss.detach().clone()
    mined[~neg_cand] = -1.0
    num_neg = max(neg_ratio * npos, min_neg_per_image * B)
    num_neg = min(num_neg, int(neg_cand.sum()))
    flat = mined.view(-1)
    neg_idx = torch.topk(flat, num_neg).indices if num_neg > 0 else torch.zeros(0, dtype=torch.long, device=flat.device)
    ce_pos = -logp[pos].gather(1, labels[pos].unsqueeze(1)).sum() if npos > 0 else cls_logits.sum() * 0
    ce_neg = bg_loss.view(-1)[neg_idx].sum()
    norm = max(npos, 1)
    if npos > 0:
        loc = F.smooth_l1_loss(box_deltas[pos], targets[pos], reduction="sum", beta=1.0)
    else:
        loc = box_deltas.sum() * 0
    return (ce_pos + ce_neg) / norm, loc / norm


def nms_np(boxes, scores, iou_thr=NMS_IOU):
    order = np.argsort(-scores, kind="stable")
    keep = []
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    while order.size:
        i = order[0]
        keep.append(i)
        if order.size == 1:
            break
        rest = order[1:]
        xx0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        yy0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        xx1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        yy1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(xx1 - xx0, 0, None) * np.clip(yy1 - yy0, 0, None)
        iou = inter / np.maximum(areas[i] + areas[rest] - inter, 1e-9)
        order = rest[iou <= iou_thr]
    return np.array(keep, dtype=np.int64)


def postprocess(cls_logits, box_deltas, anchors_np, score_thr, width=160, height=120, pre_nms_topk=400):
    """One image: logits [A,C+1], deltas [A,4] (numpy) -> list of (x0,y0,x1,y1,score,class)."""
    z = cls_logits - cls_logits.max(1, keepdims=True)
    p = np.exp(z)
    p /= p.sum(1, keepdims=True)
    out = []
    boxes_all = None
    for c in range(1, p.shape[1]):
        s = p[:, c]
        idx = np.nonzero(s >= score_thr)[0]
        if idx.size == 0:
            continue
        if idx.size > pre_nms_topk:
            idx = idx[np.argsort(-s[idx], kind="stable")[:pre_nms_topk]]
        if boxes_all is None:
            boxes_all = decode_np(box_deltas, anchors_np)
            boxes_all[:, [0, 2]] = boxes_all[:, [0, 2]].clip(0, width)
            boxes_all[:, [1, 3]] = boxes_all[:, [1, 3]].clip(0, height)
        b = boxes_all[idx]
        keep = nms_np(b, s[idx])
        for k in keep:
            out.append((*b[k], s[idx][k], c - 1))
    out.sort(key=lambda d: -d[4])
    return out[:MAX_DETS]


def _iou_one(b, gts):
    if len(gts) == 0:
        return np.zeros(0)
    iw = np.minimum(b[2], gts[:, 2]) - np.maximum(b[0], gts[:, 0])
    ih = np.minimum(b[3], gts[:, 3]) - np.maximum(b[1], gts[:, 1])
    inter = np.where((iw > 0) & (ih > 0), iw * ih, 0.0)
    union = (b[2] - b[0]) * (b[3] - b[1]) + (gts[:, 2] - gts[:, 0]) * (gts[:, 3] - gts[:, 1]) - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def voc_ap(rec, prec):
    mrec = np.concatenate([[0.0], rec, [1.0]])
    mpre = np.concatenate([[0.0], prec, [0.0]])
    for i in range(len(mpre) - 1, 0, -1):
        mpre[i - 1] = max(mpre[i - 1], mpre[i])
    i = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def voc_ap07(rec, prec):
    ap = 0.0
    for t in np.arange(0, 11) * 0.1:
        m = prec[rec >= t]
        ap += (m.max() if m.size else 0.0) / 11.0
    return float(ap)


def box_side(b):
    """sqrt(area) of xyxy boxes [k, 4+] in pixels."""
    b = np.asarray(b, np.float64)
    return np.sqrt(np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None))


def evaluate(dets_per_image, gts_per_image, class_names, score_thresholds=(0.5,), iou_thr=0.5, size_range=None):
    """dets_per_image: list of lists (x0,y0,x1,y1,score,cls); gts_per_image: list of [k,5] arrays.

    Returns a dict with per-class AP (all-point and 11-point), mAP and
    precision/recall/F1 at each score threshold (macro over classes with GT).

    size_range=(lo, hi) scores only objects whose box side sqrt(w h) lies in
    [lo, hi) pixels, as COCO's AP_small/medium/large do: the other ground
    truths are ignored (a detection that hits one is neither a hit nor a
    false alarm), and an unmatched detection outside the range is ignored.
    """
    res = {"classes": {}, "images": len(gts_per_image)}
    per_thr = {t: {"p": [], "r": [], "f1": [], "tp": 0, "fp": 0, "gt": 0} for t in score_thresholds}
    aps, aps07 = [], []
    in_range = (lambda side: (side >= size_range[0]) & (side < size_range[1])) if size_range else None
    for c, name in enumerate(class_names):
        gts_all = [g[g[:, 4] == c, :4] if len(g) else np.zeros((0, 4)) for g in gts_per_image]
        if in_range is None:
            gts, ignored = gts_all, None
        else:
            keep = [in_range(box_side(g)) for g in gts_all]
            gts = [g[k] for g, k in zip(gts_all, keep)]
            ignored = [g[~k] for g, k in zip(gts_all, keep)]
        n_gt = sum(len(g) for g in gts)
        dets = [(i, d[4], d[:4]) for i, ds in enumerate(dets_per_image) for d in ds if d[5] == c]
        order = np.argsort(-np.array([d[1] for d in dets]), kind="stable") if dets else []
        taken = [np.zeros(len(g), bool) for g in gts]
        hits, scores = [], []
        for j in order:
            i, s, b = dets[j]
            ious = _iou_one(np.asarray(b), gts[i])
            hit = False
            if ious.size:
                k = int(np.argmax(ious))
                if ious[k] > iou_thr and not taken[i][k]:
                    taken[i][k] = True
                    hit = True
            if not hit and in_range is not None:
                on_ignored = _iou_one(np.asarray(b), ignored[i])
                if (on_ignored.size and on_ignored.max() > iou_thr) or not in_range(box_side(np.asarray(b)[None]))[0]:
                    continue
            hits.append(hit)
            scores.append(s)
        hits = np.array(hits, bool)
        scores = np.array(scores, np.float64)
        row = {"gt": n_gt, "dets": int(len(hits))}
        if n_gt > 0:
            tp = np.cumsum(hits)
            fp = np.cumsum(~hits)
            rec = tp / n_gt
            prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
            row["ap_voc"] = voc_ap(rec, prec)
            row["ap_voc07"] = voc_ap07(rec, prec)
            aps.append(row["ap_voc"])
            aps07.append(row["ap_voc07"])
        for t in score_thresholds:
            m = scores >= t
            tp_t = int(hits[m].sum())
            fp_t = int(m.sum()) - tp_t
            if n_gt > 0:
                p = tp_t / (tp_t + fp_t) if tp_t + fp_t > 0 else 0.0
                r = tp_t / n_gt
                f1 = 2 * p * r / (p + r) if p + r > 0 else 0.0
                per_thr[t]["p"].append(p)
                per_thr[t]["r"].append(r)
                per_thr[t]["f1"].append(f1)
                row[f"at_{t:g}"] = {"precision": p, "recall": r, "f1": f1, "tp": tp_t, "fp": fp_t, "fn": n_gt - tp_t}
            per_thr[t]["tp"] += tp_t
            per_thr[t]["fp"] += fp_t
            per_thr[t]["gt"] += n_gt
        res["classes"][name] = row
    res["map_voc"] = float(np.mean(aps)) if aps else None
    res["map_voc07"] = float(np.mean(aps07)) if aps07 else None
    res["at_threshold"] = {}
    for t, v in per_thr.items():
        mp = v["tp"] / (v["tp"] + v["fp"]) if v["tp"] + v["fp"] else 0.0
        mr = v["tp"] / v["gt"] if v["gt"] else 0.0
        res["at_threshold"][f"{t:g}"] = {
            "mean_precision": float(np.mean(v["p"])) if v["p"] else None,
            "mean_recall": float(np.mean(v["r"])) if v["r"] else None,
            "mean_f1": float(np.mean(v["f1"])) if v["f1"] else None,
            "micro_precision": mp, "micro_recall": mr,
            "micro_f1": 2 * mp * mr / (mp + mr) if mp + mr else 0.0,
        }
    return res


def filter_threshold(dets_per_image, thr):
    return [[d for d in ds if d[4] >= thr] for ds in dets_per_image]
