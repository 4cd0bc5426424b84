//! PNG figures drawn in Rust (plotters, bitmap backend, the bundled DejaVu Sans font through
//! ab_glyph: no system fonts or libraries needed). Small helpers: line panels with markers,
//! error bars and a shaded band, bar panels, a heat map.

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Colours of successive series.
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// One line series.
pub(crate) struct Series<'a> {
    /// Legend label.
    pub label: String,
    /// Points.
    pub points: &'a [(f64, f64)],
}

/// A line panel.
pub(crate) struct LinePanel<'a> {
    /// Panel title.
    pub title: String,
    /// Axis labels.
    pub x_label: String,
    pub y_label: String,
    /// Series.
    pub series: Vec<Series<'a>>,
    /// Vertical dashed markers at these x.
    pub markers: Vec<f64>,
    /// Draw points instead of lines.
    pub points: bool,
    /// A y axis over the 2nd–98th percentiles of the values (with 0 and a margin) instead of
    /// all of them; values beyond it are drawn on the edge as triangles and counted in the
    /// title. For quantities with rare outliers (Ĉ of a replica at a slip).
    pub robust_y: bool,
    /// With `points`: each series' neighbouring points joined by a thin line as well (a curve
    /// of a few measured points, e.g. against ω); a non-finite point breaks the line.
    pub joined: bool,
    /// With `points`: each series' error bars, ± this much at each point (a series without
    /// an entry, or a non-finite value, has none).
    pub errors: Vec<&'a [f64]>,
    /// A shaded band behind the series, e.g. the chaos floor.
    pub band: Option<Band<'a>>,
}

/// A shaded band of a [`LinePanel`].
pub(crate) struct Band<'a> {
    /// Legend label.
    pub label: String,
    /// (x, low, high), in x order.
    pub points: &'a [(f64, f64, f64)],
}

/// The robust y range of `robust_y` (see [`LinePanel`]).
pub(crate) fn robust_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = vals.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    let (lo, hi) = (q(0.02).min(0.0), q(0.98).max(0.0));
    let span = (hi - lo).max(1e-12);
    (lo - 0.1 * span, hi + 0.1 * span)
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-300 {
        let d = lo.abs() * 0.01 + 1e-12;
        return (lo - d, hi + d);
    }
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plot: {e}")
}

/// Draw panels stacked in a grid (`cols` wide) into one PNG.
pub(crate) fn line_panels(
    path: &Path,
    panels: &[LinePanel],
    cols: usize,
    size: (u32, u32),
) -> Result<()> {
    register_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let rows = panels.len().div_ceil(cols.max(1));
    let areas = root.split_evenly((rows, cols.max(1)));
    for (p, area) in panels.iter().zip(areas.iter()) {
        let (x0, x1) = range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)));
        let band = p.band.as_ref().map_or(&[][..], |b| b.points);
        // the error bars' ends and the band's edges are inside the axis
        let ys = || {
            p.series
                .iter()
                .enumerate()
                .flat_map(move |(k, s)| {
                    let e = p.errors.get(k).copied().unwrap_or(&[]);
                    s.points.iter().enumerate().flat_map(move |(i, q)| {
                        let d = e.get(i).copied().filter(|d| d.is_finite()).unwrap_or(0.0);
                        [q.1 - d, q.1 + d]
                    })
                })
                .chain(band.iter().flat_map(|b| [b.1, b.2]))
        };
        let (y0, y1) = if p.robust_y {
            robust_range(ys())
        } else {
            range(ys())
        };
        let clipped = ys()
            .filter(|&y| y.is_finite() && (y < y0 || y > y1))
            .count();
        let title = if clipped > 0 {
            format!("{} ({clipped} beyond the axis, on its edge)", p.title)
        } else {
            p.title.clone()
        };
        let mut chart = ChartBuilder::on(area)
            .caption(&title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(62)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 13))
            .x_labels(6)
            .y_labels(6)
            .y_label_formatter(&|v| format_tick(*v))
            .x_label_formatter(&|v| format_tick(*v))
            .draw()
            .map_err(err)?;
        for &m in &p.markers {
            if m >= x0 && m <= x1 {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(m, y0), (m, y1)],
                        6,
                        4,
                        RGBColor(232, 137, 58).stroke_width(1),
                    ))
                    .map_err(err)?;
            }
        }
        if let Some(b) = &p.band {
            let shade = RGBColor(150, 150, 150).mix(0.25);
            // one quadrilateral between neighbouring x (a non-finite edge is a gap)
            let finite =
                |q: &(f64, f64, f64)| q.0.is_finite() && q.1.is_finite() && q.2.is_finite();
            let quads = b
                .points
                .windows(2)
                .filter(|w| finite(&w[0]) && finite(&w[1]))
                .map(|w| {
                    Polygon::new(
                        vec![
                            (w[0].0, w[0].1),
                            (w[0].0, w[0].2),
                            (w[1].0, w[1].2),
                            (w[1].0, w[1].1),
                        ],
                        shade.filled(),
                    )
                });
            chart
                .draw_series(quads)
                .map_err(err)?
                .label(b.label.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x + 2, y - 4), (x + 14, y + 4)], shade.filled())
                });
        }
        for (k, s) in p.series.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            if let (true, Some(e)) = (p.points, p.errors.get(k)) {
                let bars = s.points.iter().zip(e.iter()).filter(|(q, d)| {
                    q.0.is_finite() && q.1.is_finite() && d.is_finite() && **d > 0.0
                });
                chart
                    .draw_series(bars.map(|(&(x, y), &d)| {
                        ErrorBar::new_vertical(x, y - d, y, y + d, c.stroke_width(1), 6)
                    }))
                    .map_err(err)?;
            }
            if clipped > 0 {
                let edge = s.points.iter().filter(|q| q.1 < y0 || q.1 > y1);
                chart
                    .draw_series(edge.map(|&(x, y)| {
                        TriangleMarker::new((x, y.clamp(y0, y1)), 5, c.stroke_width(1))
                    }))
                    .map_err(err)?;
            }
            // a non-finite point (σ of a sample without backbone grains, a figure not
            // measured) is a gap, and so is one beyond a robust axis
            let drawn = |q: &(f64, f64)| {
                q.0.is_finite() && q.1.is_finite() && (!p.robust_y || (q.1 >= y0 && q.1 <= y1))
            };
            let inside: Vec<(f64, f64)> = s.points.iter().copied().filter(drawn).collect();
            if p.points && p.joined {
                // joined only between neighbours drawn
                for piece in s
                    .points
                    .split(|q| !drawn(q))
                    .filter(|piece| piece.len() > 1)
                {
                    chart
                        .draw_series(LineSeries::new(piece.iter().copied(), c.stroke_width(1)))
                        .map_err(err)?;
                }
            }
            if p.points {
                chart
                    .draw_series(inside.iter().map(|&q| Circle::new(q, 2, c.filled())))
                    .map_err(err)?
                    .label(s.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 8, y), 3, c.filled()));
            } else {
                chart
                    // a thick polyline through thousands of jagged points grows miter spikes
                    // beyond the panel: dense series are drawn one pixel wide
                    .draw_series(LineSeries::new(
                        inside.iter().copied(),
                        c.stroke_width(if inside.len() > 1000 { 1 } else { 2 }),
                    ))
                    .map_err(err)?
                    .label(s.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                    });
            }
        }
        if p.series.len() > 1 || p.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 12))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-2..1e4).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// Title and axis labels of a figure.
pub(crate) struct Labels<'a> {
    /// Title.
    pub title: &'a str,
    /// x axis.
    pub x: &'a str,
    /// y axis.
    pub y: &'a str,
}

/// A heat map of `rows` (row index on x, column on y), values coloured on a log scale.
pub(crate) fn heat_map(
    path: &Path,
    labels: &Labels,
    y_values: &[f64],
    rows: &[Vec<f64>],
    y_max: f64,
    size: (u32, u32),
) -> Result<()> {
    let (title, x_label, y_label) = (labels.title, labels.x, labels.y);
    register_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let n = rows.len().max(1);
    let ny = y_values.iter().take_while(|&&y| y <= y_max).count().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..n as f64, 0f64..y_values[ny.min(y_values.len()) - 1])
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    let vmax = rows
        .iter()
        .flat_map(|r| r.iter().take(ny))
        .cloned()
        .fold(0.0, f64::max)
        .max(1e-300);
    let dy = if y_values.len() > 1 {
        y_values[1] - y_values[0]
    } else {
        1.0
    };
    for (i, r) in rows.iter().enumerate() {
        chart
            .draw_series(r.iter().take(ny).enumerate().map(|(j, &v)| {
                let s = ((v / vmax).max(1e-4).log10() + 4.0) / 4.0;
                let c = HSLColor(0.7 * (1.0 - s), 0.9, 0.15 + 0.45 * s);
                Rectangle::new(
                    [
                        (i as f64, y_values[j] - dy / 2.0),
                        (i as f64 + 1.0, y_values[j] + dy / 2.0),
                    ],
                    c.filled(),
                )
            }))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A map of one figure over two categorical parameters: `values[i][j]` for `x_labels[i]`,
/// `y_labels[j]` (NaN: no point), each cell coloured on a linear scale and printed.
pub(crate) struct GridMap<'a> {
    /// Title.
    pub title: &'a str,
    /// Axis names.
    pub x_name: &'a str,
    /// See `x_name`.
    pub y_name: &'a str,
    /// Category labels.
    pub x_labels: &'a [String],
    /// See `x_labels`.
    pub y_labels: &'a [String],
    /// Values, by x then y.
    pub values: &'a [Vec<f64>],
}

/// Draw a [`GridMap`] into a PNG.
pub(crate) fn grid_map(path: &Path, m: &GridMap, size: (u32, u32)) -> Result<()> {
    register_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (nx, ny) = (m.x_labels.len().max(1), m.y_labels.len().max(1));
    let (lo, hi) = range(m.values.iter().flatten().cloned());
    let mut chart = ChartBuilder::on(&root)
        .caption(m.title, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..nx as f64, 0f64..ny as f64)
        .map_err(err)?;
    // a category's label at the centre of its cell, nothing between
    let label = |labels: &[String], v: f64| {
        let k = (v - 0.5).round();
        if (v - 0.5 - k).abs() < 1e-6 && k >= 0.0 {
            labels.get(k as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    let x_fmt = |v: &f64| label(m.x_labels, *v);
    let y_fmt = |v: &f64| label(m.y_labels, *v);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(m.x_name)
        .y_desc(m.y_name)
        .x_labels(nx * 2 + 1)
        .y_labels(ny * 2 + 1)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    for (i, col) in m.values.iter().enumerate() {
        for (j, &v) in col.iter().enumerate() {
            let (x0, y0) = (i as f64, j as f64);
            let fill = if v.is_finite() {
                let s = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
                RGBColor(
                    (255.0 - 200.0 * s) as u8,
                    (255.0 - 120.0 * s) as u8,
                    (255.0 - 40.0 * s) as u8,
                )
            } else {
                RGBColor(230, 230, 230)
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                    fill.filled(),
                )))
                .map_err(err)?;
            let text = if v.is_finite() {
                format!("{v:.3}")
            } else {
                "–".to_string()
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (x0 + 0.35, y0 + 0.55),
                    ("sans-serif", 13),
                )))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One replica at a slip (Ĉ = −70) among small values must not set the axis: the robust
    /// range holds the others (and 0) and leaves the outlier beyond it.
    #[test]
    fn one_outlier_does_not_set_the_robust_axis() {
        let mut v: Vec<f64> = (0..100).map(|k| 0.001 * (k % 10) as f64).collect();
        v.push(-70.0);
        let (lo, hi) = robust_range(v.iter().copied());
        assert!(
            lo > -0.01 && lo <= 0.0 && (0.009..0.02).contains(&hi),
            "{lo} {hi}"
        );
        assert!(-70.0 < lo);
        assert!(range(v.iter().copied()).0 < -70.0);
    }

    #[test]
    fn draws_a_png_with_text() {
        let dir = std::env::temp_dir().join(format!("fault-lab-fig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|k| (k as f64 * 0.1, (k as f64 * 0.1).sin()))
            .collect();
        let path = dir.join("t.png");
        line_panels(
            &path,
            &[LinePanel {
                title: "sin".into(),
                x_label: "t".into(),
                y_label: "x".into(),
                series: vec![Series {
                    label: "sin t".into(),
                    points: &pts,
                }],
                markers: vec![3.0],
                points: false,
                robust_y: false,
                joined: false,
                errors: Vec::new(),
                band: None,
            }],
            1,
            (400, 300),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 2000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
