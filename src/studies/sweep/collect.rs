//! A study's results gathered: `summary.csv` (one row per finished task), `points.csv` (mean ±
//! standard error over the seeds of each point), PNG maps of the figures over each pair of
//! parameters the study varies together, and `study.md` (every point, the criterion of the
//! paper's regime and which points meet it).
//!
//! The regime criterion (fixed here, before any result): in the Eq. (2) replicas of a point,
//! (i) ω* lies within ±0.1π of ω_AF in at least half of the stick replicas, (ii) the median
//! largest bin outside that band is below 0.01, and (iii) the median slip lasts at most 5 time
//! units. "Closest" ranks points by the median weight within ±0.1π of ω_AF.

use super::task::{TaskResult, EQ2};
use super::{value_text, Study, StudyDir};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Numbers of a task by column name (the summary's numeric columns).
pub(crate) fn figures_of(r: &TaskResult) -> Vec<(String, f64)> {
    let mut v = vec![
        ("n_grains".to_string(), r.n_grains as f64),
        ("slips_per_1000".into(), r.slips_per_1000),
        ("slip_duration_median".into(), r.slip_duration_median),
        ("slip_duration_max".into(), r.slip_duration_max),
        ("slip_size_median".into(), r.slip_size_median),
        ("slip_size_max".into(), r.slip_size_max),
        (
            "failures_per_1000".into(),
            r.failures_per_1000.unwrap_or(f64::NAN),
        ),
        (
            "failure_duration_median".into(),
            r.failure_duration_median.unwrap_or(f64::NAN),
        ),
        (
            "failure_size_median".into(),
            r.failure_size_median.unwrap_or(f64::NAN),
        ),
        ("stuck_fraction".into(), r.stuck_fraction),
        ("mean_mu".into(), r.mean_mu),
        ("mean_lz".into(), r.mean_lz),
        ("omega_af_over_pi".into(), r.omega_af / std::f64::consts::PI),
    ];
    for (name, f) in &r.spectra {
        let p = if name == EQ2 {
            String::new()
        } else {
            format!("{name}_")
        };
        v.push((format!("{p}replicas"), f.replicas as f64));
        v.push((format!("{p}near_af"), f.near_af));
        v.push((format!("{p}off_af_max"), f.off_af_max));
        v.push((format!("{p}high_peak"), f.high_peak));
        v.push((
            format!("{p}high_peak_omega_over_pi"),
            f.high_peak_omega / std::f64::consts::PI,
        ));
        v.push((format!("{p}low_weight"), f.low_weight));
        v.push((format!("{p}star_near_af_fraction"), f.star_near_af_fraction));
    }
    let pi = std::f64::consts::PI;
    v.push((
        "psd_peak_omega_far_over_pi".into(),
        r.psd_peak_omega_far / pi,
    ));
    v.push(("psd_peak_contrast_far".into(), r.psd_peak_contrast_far));
    v.push((
        "psd_peak_omega_near_over_pi".into(),
        r.psd_peak_omega_near / pi,
    ));
    v.push(("psd_peak_contrast_near".into(), r.psd_peak_contrast_near));
    v.push((
        "replicas_skipped_in_slip".into(),
        r.replicas_skipped_in_slip as f64,
    ));
    if let Some(g) = &r.ring {
        v.push(("ring_omega_over_pi".into(), g.omega / pi));
        v.push(("ring_omega_se_over_pi".into(), g.omega_se / pi));
        v.push(("ring_gamma".into(), g.gamma));
        v.push(("ring_gamma_se".into(), g.gamma_se));
        v.push(("ring_lz".into(), g.lz));
        v.push(("ring_af_ratio".into(), g.omega_af / g.omega));
    }
    v.push(("prepare_s".into(), r.prepare_s));
    v.push(("measure_s".into(), r.measure_s));
    v
}

pub(crate) use crate::measure::scan::mean_se;

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.6}")
    } else {
        String::new()
    }
}

/// What `collect` wrote.
#[derive(Debug, Clone)]
pub struct Collected {
    /// Tasks found finished.
    pub finished: usize,
    /// Tasks of the study.
    pub tasks: usize,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Points meeting the regime criterion (indices).
    pub regime: Vec<usize>,
    /// The point with the largest median weight at ω_AF.
    pub closest: Option<usize>,
}

/// Read the finished tasks of a study folder.
pub fn results(dir: &StudyDir, study: &Study) -> Result<Vec<TaskResult>> {
    let mut out = Vec::new();
    for t in study.tasks() {
        let f = dir.result_file(&t);
        if !f.is_file() {
            continue;
        }
        let text =
            std::fs::read_to_string(&f).with_context(|| format!("cannot read {}", f.display()))?;
        let r: TaskResult = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a task result", f.display()))?;
        out.push(r);
    }
    Ok(out)
}

/// Write summary.csv, points.csv, the maps and study.md into the study folder.
pub fn collect(dir: &StudyDir, study: &Study) -> Result<Collected> {
    let res = results(dir, study)?;
    let t = Table::new(study, &res);
    let mut files = Vec::new();
    let p = dir.root.join("summary.csv");
    super::write_atomic(&p, t.summary_csv().as_bytes())?;
    files.push(p);
    let p = dir.root.join("points.csv");
    super::write_atomic(&p, t.points_csv().as_bytes())?;
    files.push(p);
    files.extend(t.maps(dir)?);
    // the regime criterion and the report
    let meets = |pi: usize| {
        t.stat(pi, "star_near_af_fraction").0 >= 0.5
            && t.stat(pi, "off_af_max").0 < 0.01
            && t.stat(pi, "slip_duration_median").0 <= 5.0
    };
    let regime: Vec<usize> = t.by_point.keys().cloned().filter(|&pi| meets(pi)).collect();
    let closest = t
        .by_point
        .keys()
        .cloned()
        .filter(|&pi| t.stat(pi, "near_af").0.is_finite())
        .max_by(|&a, &b| t.stat(a, "near_af").0.total_cmp(&t.stat(b, "near_af").0));
    let p = dir.root.join("study.md");
    super::write_atomic(&p, t.report(&regime, closest).as_bytes())?;
    files.push(p);
    Ok(Collected {
        finished: res.len(),
        tasks: study.tasks().len(),
        files,
        regime,
        closest,
    })
}

/// The finished tasks' figures, by task and by point, with the study's keys: what every
/// output of [`collect`] is written from.
struct Table<'a> {
    study: &'a Study,
    res: &'a [TaskResult],
    keys: Vec<String>,
    points: Vec<super::Point>,
    /// The union of the numeric columns, in first-seen order.
    cols: Vec<String>,
    /// Each task's figures by column, computed once (keyed by task index).
    by_task: BTreeMap<usize, BTreeMap<String, f64>>,
    by_point: BTreeMap<usize, Vec<&'a TaskResult>>,
}

impl<'a> Table<'a> {
    fn new(study: &'a Study, res: &'a [TaskResult]) -> Self {
        let mut cols: Vec<String> = Vec::new();
        for r in res {
            for (c, _) in figures_of(r) {
                if !cols.contains(&c) {
                    cols.push(c);
                }
            }
        }
        let by_task = res
            .iter()
            .map(|r| (r.task.index, figures_of(r).into_iter().collect()))
            .collect();
        let mut by_point: BTreeMap<usize, Vec<&TaskResult>> = BTreeMap::new();
        for r in res {
            by_point.entry(r.task.point_index).or_default().push(r);
        }
        Self {
            study,
            res,
            keys: study.varied_keys(),
            points: study.points(),
            cols,
            by_task,
            by_point,
        }
    }

    fn value(&self, r: &TaskResult, c: &str) -> f64 {
        self.by_task
            .get(&r.task.index)
            .and_then(|f| f.get(c))
            .copied()
            .unwrap_or(f64::NAN)
    }

    fn point_value(&self, pi: usize, k: &str) -> String {
        self.points[pi]
            .get(k)
            .or_else(|| self.study.base.get(k))
            .map_or_else(|| "default".to_string(), value_text)
    }

    /// Mean ± standard error of column `c` over point `pi`'s seeds.
    fn stat(&self, pi: usize, c: &str) -> (f64, f64) {
        let v: Vec<f64> = self
            .by_point
            .get(&pi)
            .map(|rs| rs.iter().map(|r| self.value(r, c)).collect())
            .unwrap_or_default();
        mean_se(&v)
    }

    /// `summary.csv`: a row per task.
    fn summary_csv(&self) -> String {
        let (keys, cols) = (self.keys.as_slice(), self.cols.as_slice());
        let mut summary = String::from("task,point");
        for k in keys {
            let _ = write!(summary, ",{k}");
        }
        summary.push_str(",seed");
        for c in cols {
            let _ = write!(summary, ",{c}");
        }
        summary.push('\n');
        for r in self.res {
            let _ = write!(summary, "{},{}", r.task.index, r.task.point_index);
            for k in keys {
                let _ = write!(summary, ",{}", self.point_value(r.task.point_index, k));
            }
            let _ = write!(summary, ",{}", r.task.seed);
            for c in cols {
                let _ = write!(summary, ",{}", num(self.value(r, c)));
            }
            summary.push('\n');
        }
        summary
    }

    /// `points.csv`: per point, mean ± se over its seeds.
    fn points_csv(&self) -> String {
        let (keys, cols, by_point) = (self.keys.as_slice(), self.cols.as_slice(), &self.by_point);
        let mut pts = String::from("point");
        for k in keys {
            let _ = write!(pts, ",{k}");
        }
        pts.push_str(",seeds");
        for c in cols {
            let _ = write!(pts, ",{c},{c}_se");
        }
        pts.push('\n');
        for &pi in by_point.keys() {
            let _ = write!(pts, "{pi}");
            for k in keys {
                let _ = write!(pts, ",{}", self.point_value(pi, k));
            }
            let _ = write!(pts, ",{}", by_point[&pi].len());
            for c in cols {
                let (m, se) = self.stat(pi, c);
                let _ = write!(pts, ",{},{}", num(m), num(se));
            }
            pts.push('\n');
        }
        pts
    }

    /// The maps over each pair of keys that the grid varies together; returns their paths.
    fn maps(&self, dir: &StudyDir) -> Result<Vec<PathBuf>> {
        let (study, cols, by_point, points) =
            (self.study, &self.cols, &self.by_point, &self.points);
        let mut files = Vec::new();
        let grid_keys: Vec<&String> = study.grid.keys().collect();
        let map_figures = [
            ("near_af", "median Ĉ within ±0.1π of ω_AF (Eq. 2)"),
            ("off_af_max", "median largest bin off ω_AF (Eq. 2)"),
            (
                "star_near_af_fraction",
                "fraction of replicas with ω* at ω_AF",
            ),
            ("slips_per_1000", "slips (both classes) per 1000 time units"),
            ("failures_per_1000", "failures per 1000 time units"),
            ("slip_duration_median", "median slip duration"),
            (
                "psd_peak_contrast_far",
                "backbone velocity PSD peak contrast (far)",
            ),
        ];
        for a in 0..grid_keys.len() {
            for b in a + 1..grid_keys.len() {
                let (kx, ky) = (grid_keys[a], grid_keys[b]);
                let xs = &study.grid[kx];
                let ys = &study.grid[ky];
                let others: Vec<&String> = grid_keys
                    .iter()
                    .filter(|k| **k != kx && **k != ky)
                    .cloned()
                    .collect();
                for (fig, title) in map_figures {
                    if !cols.iter().any(|c| c == fig) {
                        continue;
                    }
                    // cells: the grid points with these x, y (averaged over the other grid keys)
                    let values: Vec<Vec<f64>> = xs
                        .iter()
                        .map(|x| {
                            ys.iter()
                                .map(|y| {
                                    let v: Vec<f64> = by_point
                                        .keys()
                                        .filter(|&&pi| {
                                            let p = &points[pi];
                                            p.len() == grid_keys.len()
                                                && p.get(kx) == Some(x)
                                                && p.get(ky) == Some(y)
                                        })
                                        .map(|&pi| self.stat(pi, fig).0)
                                        .collect();
                                    mean_se(&v).0
                                })
                                .collect()
                        })
                        .collect();
                    let xl: Vec<String> = xs.iter().map(value_text).collect();
                    let yl: Vec<String> = ys.iter().map(value_text).collect();
                    let name = format!(
                        "map_{}_{}_{}.png",
                        kx.replace('.', "-"),
                        ky.replace('.', "-"),
                        fig
                    );
                    let full_title = if others.is_empty() {
                        title.to_string()
                    } else {
                        format!("{title} (mean over the other grid keys)")
                    };
                    let path = dir.root.join(&name);
                    crate::studies::figures::grid_map(
                        &path,
                        &crate::studies::figures::GridMap {
                            title: &full_title,
                            x_name: kx,
                            y_name: ky,
                            x_labels: &xl,
                            y_labels: &yl,
                            values: &values,
                        },
                        (640, 480),
                    )?;
                    files.push(path);
                }
            }
        }

        Ok(files)
    }

    /// `study.md`: the criterion, its verdict and every point's figures.
    fn report(&self, regime: &[usize], closest: Option<usize>) -> String {
        let (study, res, cols, by_point, points) = (
            self.study,
            self.res,
            &self.cols,
            &self.by_point,
            &self.points,
        );
        let stat = |pi: usize, c: &str| self.stat(pi, c);
        let mut md = String::new();
        let _ = writeln!(md, "# Study `{}`\n", study.name);
        if !study.description.is_empty() {
            let _ = writeln!(md, "{}\n", study.description.trim());
        }
        let _ = writeln!(
            md,
            "{} of {} tasks finished ({} points × {} seeds). Written by `fault-lab sweep collect` \
         (fault-lab {}).\n",
            res.len(),
            study.tasks().len(),
            points.len(),
            study.seeds.len(),
            env!("CARGO_PKG_VERSION")
        );
        md.push_str(
        "Criterion of the paper's regime (fixed before the runs): in the Eq. (2) stick replicas, \
         ω* within ±0.1π of ω_AF in at least half of them, the median largest bin outside that \
         band below 0.01, and the median slip at most 5 time units long.\n\n",
    );
        if regime.is_empty() {
            md.push_str("**No point of this study meets the criterion.**\n\n");
        } else {
            let _ = writeln!(md, "**Points meeting the criterion: {regime:?}.**\n");
        }
        if let Some(c) = closest {
            let _ = writeln!(
                md,
                "Largest median weight within ±0.1π of ω_AF: point {c} ({}), {:.4} ± {:.4}.\n",
                label_of(&points[c]),
                stat(c, "near_af").0,
                stat(c, "near_af").1
            );
        }
        let shown = [
            ("slips_per_1000", "slips/1000"),
            ("failures_per_1000", "failures/1000"),
            ("slip_duration_median", "slip dur."),
            ("stuck_fraction", "stuck"),
            ("mean_mu", "μ_eff"),
            ("omega_af_over_pi", "ω_AF/π"),
            ("near_af", "Ĉ at ω_AF"),
            ("off_af_max", "max off ω_AF"),
            ("high_peak", "max bin >0.5π"),
            ("high_peak_omega_over_pi", "its ω/π"),
            ("low_weight", "weight <0.15π"),
            ("star_near_af_fraction", "ω* at ω_AF"),
            ("psd_peak_omega_far_over_pi", "PSD peak ω/π"),
            ("psd_peak_contrast_far", "PSD contrast"),
        ];
        md.push_str("Every point, mean ± standard error over its seeds (Eq. (2) replicas):\n\n| point | parameters | seeds |");
        for (_, h) in shown {
            let _ = write!(md, " {h} |");
        }
        md.push_str("\n|---|---|---|");
        for _ in shown {
            md.push_str("---|");
        }
        md.push('\n');
        for &pi in by_point.keys() {
            let _ = write!(
                md,
                "| {pi} | {} | {} |",
                label_of(&points[pi]),
                by_point[&pi].len()
            );
            for (c, _) in shown {
                let (m, se) = stat(pi, c);
                if m.is_finite() {
                    if se.is_finite() {
                        let _ = write!(md, " {m:.3} ± {se:.3} |");
                    } else {
                        let _ = write!(md, " {m:.3} |");
                    }
                } else {
                    md.push_str(" – |");
                }
            }
            md.push('\n');
        }
        let variants: Vec<String> = cols
            .iter()
            .filter_map(|c| c.strip_suffix("_near_af").map(str::to_string))
            .collect();
        if !variants.is_empty() {
            md.push_str("\nMeasurement variants beside Eq. (2): median Ĉ within ±0.1π of ω_AF / fraction of replicas with ω* there:\n\n| point | eq2 |");
            for v in &variants {
                let _ = write!(md, " {v} |");
            }
            md.push_str("\n|---|---|");
            for _ in &variants {
                md.push_str("---|");
            }
            md.push('\n');
            for &pi in by_point.keys() {
                let _ = write!(
                    md,
                    "| {pi} | {:.3} / {:.2} |",
                    stat(pi, "near_af").0,
                    stat(pi, "star_near_af_fraction").0
                );
                for v in &variants {
                    let _ = write!(
                        md,
                        " {:.3} / {:.2} |",
                        stat(pi, &format!("{v}_near_af")).0,
                        stat(pi, &format!("{v}_star_near_af_fraction")).0
                    );
                }
                md.push('\n');
            }
        }
        md
    }
}

fn label_of(p: &super::Point) -> String {
    if p.is_empty() {
        return "base".to_string();
    }
    p.iter()
        .map(|(k, v)| format!("{k}={}", value_text(v)))
        .collect::<Vec<_>>()
        .join(" ")
}
