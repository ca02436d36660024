//! Line charts for study summaries: panels side by side sharing an x axis,
//! series with optional interval bars, and marked x values.

use navigator::image::RgbImage;

use crate::draw::{self, Canvas, Rgb};
use crate::plot::nice_step;

/// One point of a series, with an optional interval (e.g. a 95 % Wilson
/// interval of a pass rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub interval: Option<(f64, f64)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub colour: Rgb,
    pub width: f32,
    pub points: Vec<Point>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub title: String,
    /// The y axis runs from 0 to this.
    pub y_max: f64,
    pub series: Vec<Series>,
}

/// A vertical line at an x value, labelled.
#[derive(Clone, Debug, PartialEq)]
pub struct XMark {
    pub x: f64,
    pub label: String,
}

/// Colours for series, in order.
pub const PALETTE: [Rgb; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// A lighter shade of `c`, for thin per-scenario lines under a pooled one.
pub fn light(c: Rgb) -> Rgb {
    c.map(|v| ((u16::from(v) + 2 * 255) / 3) as u8)
}

const PANEL_W: u32 = 520;
const PANEL_H: u32 = 400;
const LEGEND_LINE_PX: f32 = 15.0;

/// Panels side by side over one x axis.
pub fn render(title: &str, x_label: &str, panels: &[Panel], marks: &[XMark]) -> RgbImage {
    let legend: Vec<&Series> = panels.iter().flat_map(|p| &p.series).fold(Vec::new(), |mut v, s| {
        if !v.iter().any(|t: &&Series| t.label == s.label) {
            v.push(s);
        }
        v
    });
    let legend_h = (legend.len() as f32 * LEGEND_LINE_PX + 10.0) as u32;
    let (w, h) = (PANEL_W * panels.len().max(1) as u32, PANEL_H + legend_h);
    let mut img = RgbImage::filled(w, h, [255, 255, 255]);
    let mut c = Canvas::new(&mut img);
    c.text(10.0, 8.0, 15.0, draw::BLACK, title);
    let xs: Vec<f64> = panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|p| p.x)))
        .chain(marks.iter().map(|m| m.x))
        .collect();
    let (mut x_lo, mut x_hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(*x), b.max(*x)));
    if !x_lo.is_finite() {
        (x_lo, x_hi) = (0.0, 1.0);
    }
    if x_hi - x_lo < 1e-12 {
        (x_lo, x_hi) = (x_lo - 0.5, x_hi + 0.5);
    }
    let pad = 0.05 * (x_hi - x_lo);
    let (x_lo, x_hi) = (x_lo - pad, x_hi + pad);
    for (pi, panel) in panels.iter().enumerate() {
        let ox = (pi as u32 * PANEL_W) as f32;
        let (x0, y0, x1, y1) = (ox + 60.0, 56.0, ox + PANEL_W as f32 - 20.0, PANEL_H as f32 - 50.0);
        let y_max = if panel.y_max > 0.0 { panel.y_max } else { 1.0 };
        let px = |x: f64, y: f64| {
            (
                x0 + ((x - x_lo) / (x_hi - x_lo)) as f32 * (x1 - x0),
                y1 - (y.clamp(0.0, y_max) / y_max) as f32 * (y1 - y0),
            )
        };
        c.text(x0, 32.0, 13.0, draw::BLACK, &panel.title);
        let xs = nice_step(x_hi - x_lo, 6.0);
        let mut t = (x_lo / xs).ceil() * xs;
        while t <= x_hi + 1e-9 {
            let (x, _) = px(t, 0.0);
            c.line(x, y0, x, y1, [225, 225, 225], 1.0);
            let s = format_tick(t, xs);
            c.text(x - draw::text_width(11.0, &s) / 2.0, y1 + 6.0, 11.0, draw::BLACK, &s);
            t += xs;
        }
        let ys = nice_step(y_max, 5.0);
        let mut v = 0.0;
        while v <= y_max + 1e-9 {
            let (_, y) = px(x_lo, v);
            c.line(x0, y, x1, y, [225, 225, 225], 1.0);
            let s = format_tick(v, ys);
            c.text(x0 - 8.0 - draw::text_width(11.0, &s), y - 7.0, 11.0, draw::BLACK, &s);
            v += ys;
        }
        c.line(x0, y1, x1, y1, draw::BLACK, 1.5);
        c.line(x0, y0, x0, y1, draw::BLACK, 1.5);
        c.text(
            0.5 * (x0 + x1) - draw::text_width(12.0, x_label) / 2.0,
            y1 + 24.0,
            12.0,
            draw::BLACK,
            x_label,
        );
        for (mi, m) in marks.iter().enumerate() {
            let (x, _) = px(m.x, 0.0);
            let mut y = y0;
            while y < y1 {
                c.line(x, y, x, (y + 6.0).min(y1), draw::MAGENTA, 1.5);
                y += 10.0;
            }
            // Beside the line, on whichever side the label fits.
            let tw = draw::text_width(11.0, &m.label);
            let tx = if x + 4.0 + tw > x1 { x - 4.0 - tw } else { x + 4.0 };
            c.text(tx, y0 + 2.0 + 14.0 * mi as f32, 11.0, draw::MAGENTA, &m.label);
        }
        for s in &panel.series {
            let pts: Vec<(f32, f32)> = s.points.iter().map(|p| px(p.x, p.y)).collect();
            c.polyline(&pts, s.colour, s.width);
            for p in &s.points {
                let (x, y) = px(p.x, p.y);
                if let Some((lo, hi)) = p.interval {
                    let (_, ylo) = px(p.x, lo);
                    let (_, yhi) = px(p.x, hi);
                    c.line(x, ylo, x, yhi, s.colour, 1.2);
                    c.line(x - 4.0, ylo, x + 4.0, ylo, s.colour, 1.2);
                    c.line(x - 4.0, yhi, x + 4.0, yhi, s.colour, 1.2);
                }
                c.disc(x, y, (s.width + 1.0).min(4.0), s.colour);
            }
        }
    }
    for (i, s) in legend.iter().enumerate() {
        let y = PANEL_H as f32 + 4.0 + i as f32 * LEGEND_LINE_PX;
        c.line(16.0, y + 7.0, 46.0, y + 7.0, s.colour, s.width);
        c.text(54.0, y, 11.0, draw::BLACK, &s.label);
    }
    img
}

fn format_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    };
    // No "-0.0" for a tick that is zero up to rounding.
    let v = if v.abs() < 1e-9 * step.abs().max(1e-9) { 0.0 } else { v };
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_draws_its_series_and_marks() {
        let panel = Panel {
            title: "pass rate".into(),
            y_max: 1.0,
            series: vec![Series {
                label: "sweeps".into(),
                colour: PALETTE[1],
                width: 2.5,
                points: vec![
                    Point {
                        x: 0.5,
                        y: 0.2,
                        interval: Some((0.1, 0.4)),
                    },
                    Point {
                        x: 1.0,
                        y: 1.0,
                        interval: None,
                    },
                ],
            }],
        };
        let img = render(
            "t",
            "recall",
            &[panel],
            &[XMark {
                x: 0.84,
                label: "network".into(),
            }],
        );
        let near = |c: Rgb| {
            img.pixels()
                .iter()
                .any(|p| p.iter().zip(c).all(|(a, b)| (i16::from(*a) - i16::from(b)).abs() < 40))
        };
        assert!(near(PALETTE[1]), "series drawn");
        assert!(near(draw::MAGENTA), "mark drawn");
        assert_eq!(img.width(), PANEL_W);
    }

    #[test]
    fn ticks_have_the_decimals_of_their_step() {
        assert_eq!(format_tick(0.25, 0.05), "0.25");
        assert_eq!(format_tick(2.0, 1.0), "2");
        assert_eq!(format_tick(0.2, 0.2), "0.2");
        assert_eq!(format_tick(-0.0, 0.5), "0.0");
    }
}
