//! SSD post-processing: anchor generation, box decoding, softmax and
//! class-wise non-maximum suppression (see `tools/train/CONTRACT.md`).

use serde::{Deserialize, Serialize};

use crate::perception::BoundingBox;

/// One feature map's anchors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorLevel {
    pub stride: f32,
    pub fm_h: usize,
    pub fm_w: usize,
    /// `[width, height]` in input pixels.
    pub sizes: Vec<[f32; 2]>,
    /// Sub-positions per cell along each axis (1 when absent): a cell holds
    /// `subpixel x subpixel` anchor centres, row-major, each with every size,
    /// at `((x + (sx + 0.5) / subpixel) * stride, (y + (sy + 0.5) / subpixel) * stride)`.
    /// A head predicting them all from one feature cell puts small objects'
    /// anchors a fraction of a stride from their centres.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub subpixel: usize,
}

fn one() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

/// An anchor box: centre and size in input pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchor {
    pub cx: f32,
    pub cy: f32,
    pub w: f32,
    pub h: f32,
}

/// Anchors in the contract's order: level, then row, then column, then
/// sub-position (row-major, see [`AnchorLevel::subpixel`]), then size.
pub fn anchors(levels: &[AnchorLevel]) -> Vec<Anchor> {
    let mut out = Vec::new();
    for l in levels {
        let n = l.subpixel.max(1);
        for y in 0..l.fm_h {
            for x in 0..l.fm_w {
                for sy in 0..n {
                    for sx in 0..n {
                        let cx = (x as f32 + (sx as f32 + 0.5) / n as f32) * l.stride;
                        let cy = (y as f32 + (sy as f32 + 0.5) / n as f32) * l.stride;
                        out.extend(l.sizes.iter().map(|s| Anchor {
                            cx,
                            cy,
                            w: s[0],
                            h: s[1],
                        }));
                    }
                }
            }
        }
    }
    out
}

/// SSD box decoding with variances (0.1, 0.2).
pub fn decode(a: &Anchor, d: [f32; 4]) -> BoundingBox {
    let cx = a.cx + d[0] * 0.1 * a.w;
    let cy = a.cy + d[1] * 0.1 * a.h;
    let w = a.w * (d[2] * 0.2).clamp(-10.0, 10.0).exp();
    let h = a.h * (d[3] * 0.2).clamp(-10.0, 10.0).exp();
    BoundingBox {
        x_min: cx - 0.5 * w,
        y_min: cy - 0.5 * h,
        x_max: cx + 0.5 * w,
        y_max: cy + 0.5 * h,
    }
}

/// In-place softmax of one row of logits.
pub fn softmax(row: &mut [f32]) {
    let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for v in row.iter_mut() {
        *v = (*v - m).exp();
        sum += *v;
    }
    if sum > 0.0 {
        for v in row.iter_mut() {
            *v /= sum;
        }
    }
}

/// A candidate before suppression: box, class index (0-based, background excluded), score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub bbox: BoundingBox,
    pub class: usize,
    pub score: f32,
}

/// Decodes network outputs (`logits`: `A x (C + 1)`, `deltas`: `A x 4`) into
/// candidates above `score_threshold`, then applies class-wise NMS and keeps
/// at most `max_detections`, best first.
pub fn postprocess(
    logits: &[f32],
    deltas: &[f32],
    anchors: &[Anchor],
    classes: usize,
    score_threshold: f32,
    nms_iou: f32,
    max_detections: usize,
) -> Vec<Candidate> {
    let stride = classes + 1;
    let mut cands = Vec::new();
    let mut row = vec![0.0f32; stride];
    // A class's softmax score is at most exp(logit - max logit): anchors
    // where no class comes within ln(threshold) of the maximum (with a
    // margin for rounding) cannot pass, and skip the exponentials.
    let min_gap = if score_threshold > 0.0 {
        score_threshold.ln() - 1e-3
    } else {
        f32::NEG_INFINITY
    };
    for (i, a) in anchors.iter().enumerate() {
        let Some(l) = logits.get(i * stride..(i + 1) * stride) else {
            break;
        };
        let Some(d) = deltas.get(i * 4..i * 4 + 4) else {
            break;
        };
        let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if !l.iter().skip(1).any(|&v| v - max >= min_gap) {
            continue;
        }
        row.copy_from_slice(l);
        softmax(&mut row);
        for (c, &p) in row.iter().enumerate().skip(1) {
            if p >= score_threshold {
                cands.push(Candidate {
                    bbox: decode(a, [d[0], d[1], d[2], d[3]]),
                    class: c - 1,
                    score: p,
                });
            }
        }
    }
    nms(cands, nms_iou, max_detections)
}

/// Class-wise greedy non-maximum suppression (stable for equal scores).
pub fn nms(mut cands: Vec<Candidate>, iou_threshold: f32, max_detections: usize) -> Vec<Candidate> {
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<Candidate> = Vec::new();
    for c in cands {
        if keep.len() >= max_detections {
            break;
        }
        if keep
            .iter()
            .any(|k| k.class == c.class && k.bbox.iou(&c.bbox) > iou_threshold)
        {
            continue;
        }
        keep.push(c);
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipping_hopeless_anchors_changes_no_detection() {
        let classes = 3;
        let n = 400;
        let anchors: Vec<Anchor> = (0..n)
            .map(|i| Anchor {
                cx: (i % 20) as f32 * 8.0,
                cy: (i / 20) as f32 * 6.0,
                w: 16.0,
                h: 12.0,
            })
            .collect();
        // Irregular logits; some anchors close to the threshold.
        let logits: Vec<f32> = (0..n * (classes + 1))
            .map(|i| ((i * 2654435761usize) % 1000) as f32 / 1000.0 * 6.0 - 3.0)
            .collect();
        let deltas: Vec<f32> = (0..n * 4).map(|i| ((i * 40503) % 100) as f32 / 500.0 - 0.1).collect();
        for thr in [0.01f32, 0.3, 0.5, 0.9] {
            let got = postprocess(&logits, &deltas, &anchors, classes, thr, 0.45, 1000);
            // Reference: the softmax of every anchor.
            let mut cands = Vec::new();
            for (i, a) in anchors.iter().enumerate() {
                let mut row = logits[i * 4..i * 4 + 4].to_vec();
                softmax(&mut row);
                for (c, &p) in row.iter().enumerate().skip(1) {
                    if p >= thr {
                        let d = &deltas[i * 4..i * 4 + 4];
                        cands.push(Candidate {
                            bbox: decode(a, [d[0], d[1], d[2], d[3]]),
                            class: c - 1,
                            score: p,
                        });
                    }
                }
            }
            let want = nms(cands, 0.45, 1000);
            assert!(
                thr > 0.5 || !want.is_empty(),
                "threshold {thr}: the fixture gives no detection"
            );
            assert_eq!(format!("{got:?}"), format!("{want:?}"), "threshold {thr}");
        }
    }

    #[test]
    fn anchors_follow_the_contract_order() {
        let levels = vec![
            AnchorLevel {
                stride: 8.0,
                fm_h: 2,
                fm_w: 3,
                sizes: vec![[8.0, 8.0], [16.0, 8.0]],
                subpixel: 1,
            },
            AnchorLevel {
                stride: 16.0,
                fm_h: 1,
                fm_w: 2,
                sizes: vec![[32.0, 32.0]],
                subpixel: 1,
            },
        ];
        let a = anchors(&levels);
        assert_eq!(a.len(), 2 * 3 * 2 + 2);
        assert_eq!((a[0].cx, a[0].cy, a[0].w), (4.0, 4.0, 8.0));
        assert_eq!((a[1].cx, a[1].w), (4.0, 16.0), "sizes vary fastest");
        assert_eq!((a[2].cx, a[2].cy), (12.0, 4.0), "then columns");
        assert_eq!((a[6].cx, a[6].cy), (4.0, 12.0), "then rows");
        assert_eq!((a[12].cx, a[12].cy, a[12].w), (8.0, 8.0, 32.0), "then levels");
    }

    #[test]
    fn sub_positions_come_between_the_column_and_the_size() {
        let level: AnchorLevel =
            serde_json::from_str(r#"{"stride": 4, "fm_h": 2, "fm_w": 3, "sizes": [[6, 4], [8, 8]], "subpixel": 2}"#)
                .expect("level");
        let a = anchors(std::slice::from_ref(&level));
        assert_eq!(a.len(), 2 * 3 * 4 * 2);
        let c = |i: usize| (a[i].cx, a[i].cy, a[i].w);
        // Cell (0, 0): sub-positions (0, 0), (0, 1), (1, 0), (1, 1), a pixel
        // either side of the cell's centre (2, 2), each with both sizes.
        assert_eq!(c(0), (1.0, 1.0, 6.0));
        assert_eq!(c(1), (1.0, 1.0, 8.0), "sizes vary fastest");
        assert_eq!(c(2), (3.0, 1.0, 6.0), "then sub-columns");
        assert_eq!(c(4), (1.0, 3.0, 6.0), "then sub-rows");
        assert_eq!(c(8), (5.0, 1.0, 6.0), "then columns");
        assert_eq!(c(24), (1.0, 5.0, 6.0), "then rows");
        // Absent, it is 1: the plain grid, and written back without it.
        let plain: AnchorLevel =
            serde_json::from_str(r#"{"stride": 4, "fm_h": 1, "fm_w": 1, "sizes": [[6, 4]]}"#).expect("level");
        assert_eq!(plain.subpixel, 1);
        assert_eq!(anchors(std::slice::from_ref(&plain))[0].cx, 2.0);
        assert!(!serde_json::to_string(&plain).expect("json").contains("subpixel"));
    }

    #[test]
    fn decoding_zero_deltas_gives_the_anchor() {
        let a = Anchor {
            cx: 10.0,
            cy: 20.0,
            w: 8.0,
            h: 4.0,
        };
        let b = decode(&a, [0.0; 4]);
        assert_eq!((b.x_min, b.y_min, b.x_max, b.y_max), (6.0, 18.0, 14.0, 22.0));
        let b = decode(&a, [1.0, -1.0, 5.0, 0.0]);
        assert!((0.5 * (b.x_min + b.x_max) - 10.8).abs() < 1e-5);
        assert!((0.5 * (b.y_min + b.y_max) - 19.6).abs() < 1e-5);
        assert!((b.width() - 8.0 * 1f32.exp()).abs() < 1e-4);
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes_per_class() {
        let bb = |x: f32| BoundingBox {
            x_min: x,
            y_min: 0.0,
            x_max: x + 10.0,
            y_max: 10.0,
        };
        let c = |x, class, score| Candidate {
            bbox: bb(x),
            class,
            score,
        };
        let out = nms(
            vec![c(0.0, 0, 0.6), c(1.0, 0, 0.9), c(1.0, 1, 0.5), c(30.0, 0, 0.4)],
            0.45,
            10,
        );
        assert_eq!(out.len(), 3);
        assert_eq!((out[0].class, out[0].score), (0, 0.9));
        assert_eq!(out[1].class, 1, "other classes are not suppressed");
        assert_eq!(out[2].bbox.x_min, 30.0);
        assert_eq!(nms(vec![c(0.0, 0, 0.6), c(50.0, 0, 0.9)], 0.45, 1).len(), 1);
    }

    #[test]
    fn postprocess_thresholds_softmax_scores() {
        let anchors = vec![
            Anchor {
                cx: 5.0,
                cy: 5.0,
                w: 10.0,
                h: 10.0,
            },
            Anchor {
                cx: 50.0,
                cy: 5.0,
                w: 10.0,
                h: 10.0,
            },
        ];
        // Anchor 0: class 1 (index 0) strongly; anchor 1: background.
        let logits = [0.0, 5.0, 0.0, 5.0, 0.0, 0.0];
        let deltas = [0.0; 8];
        let out = postprocess(&logits, &deltas, &anchors, 2, 0.5, 0.45, 10);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].class, 0);
        assert!(out[0].score > 0.9);
    }
}
