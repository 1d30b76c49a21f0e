//! Learning curves as PNG (plotters): success rate and mean episode reward against env steps.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::{Result, TrainError};

/// One curve: `(x, y)` points and a legend name.
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Points, x ascending.
    pub points: Vec<(f64, f64)>,
    /// Also draw a dot at every point (for sparse series such as evaluations).
    pub markers: bool,
}

/// One panel of [`plot_panels`]: title, y-axis label, y range, curves.
pub type Panel<'a> = (&'a str, &'a str, (f64, f64), Vec<Series>);

/// System fonts tried for labels (plotters draws text only with a registered font; none is shipped).
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers the first system font found as `sans-serif`; false when there is none (the plot is then
/// drawn without text).
fn register_font() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::RunDir {
        path: path.to_path_buf(),
        message: format!("drawing the plot failed: {e}"),
    }
}

/// The legend of a chart's labelled series, in its corner.
fn draw_legend<'a, 'b: 'a>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    path: &Path,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_err(path, e))
}

/// Draws `panels` (title, y label, y range, series) stacked vertically into a PNG at `path`, with
/// `x_label` under each panel.
pub fn plot_panels(path: &Path, x_label: &str, panels: &[Panel<'_>]) -> Result<()> {
    let text = register_font();
    let root = BitMapBackend::new(path, (900, 360 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let areas = root.split_evenly((panels.len(), 1));
    let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (area, (title, y_label, (y0, y1), series)) in areas.iter().zip(panels) {
        let x_max = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .fold(1.0f64, f64::max);
        let mut b = ChartBuilder::on(area);
        b.margin(12);
        if text {
            b.caption(*title, ("sans-serif", 20))
                .x_label_area_size(40)
                .y_label_area_size(60);
        }
        let mut chart = b
            .build_cartesian_2d(0.0..x_max, *y0..*y1)
            .map_err(|e| plot_err(path, e))?;
        let mut mesh = chart.configure_mesh();
        let x_fmt = |v: &f64| {
            if x_max >= 1e6 {
                format!("{:.1}M", v / 1e6)
            } else if x_max >= 1e3 {
                format!("{:.0}k", v / 1e3)
            } else {
                format!("{v:.0}")
            }
        };
        // Whole numbers for wide ranges (success %, rewards), one decimal for narrow ones (log10 loss).
        let y_fmt = |v: &f64| {
            if (y1 - y0).abs() < 10.0 {
                format!("{v:.1}")
            } else {
                format!("{v:.0}")
            }
        };
        if text {
            mesh.x_desc(x_label)
                .y_desc(*y_label)
                .x_label_formatter(&x_fmt)
                .y_label_formatter(&y_fmt);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| plot_err(path, e))?;
        for (s, c) in series.iter().zip(colors.iter().cycle()) {
            let line = chart
                .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?;
            if text {
                let c = *c;
                line.label(s.name.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c));
            }
            if s.markers {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 5, c.filled())))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        if text && series.len() > 1 {
            draw_legend(&mut chart, path)?;
        }
    }
    root.present().map_err(|e| plot_err(path, e))?;
    Ok(())
}

/// The learning curve of one run from its `metrics.jsonl` lines: train success (%) and mean episode
/// reward against env steps, smoothed over `window` logged episodes-ends.
pub fn learning_curve(
    path: &Path,
    name: &str,
    metrics: &[serde_json::Value],
    window: usize,
) -> Result<()> {
    let ends: Vec<(f64, f64, f64)> = metrics
        .iter()
        .filter_map(|m| {
            Some((
                m["env_steps"].as_f64()?,
                m["success_rate"].as_f64()?,
                m["episode_reward"].as_f64()?,
            ))
        })
        .collect();
    let smooth = |k: usize| -> Vec<(f64, f64)> {
        (0..ends.len())
            .map(|i| {
                let lo = i.saturating_sub(window.max(1) - 1);
                let w = &ends[lo..=i];
                let v = w
                    .iter()
                    .map(|e| if k == 1 { 100.0 * e.1 } else { e.2 })
                    .sum::<f64>()
                    / w.len() as f64;
                (ends[i].0, v)
            })
            .collect()
    };
    let rewards = smooth(2);
    let (r0, r1) = rewards
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (r0, r1) = if r0 < r1 {
        (r0, r1)
    } else {
        (r0 - 1.0, r0 + 1.0)
    };
    // Snapshot selection's validations (mean action), as markers beside the training curve.
    let validation: Vec<(f64, f64)> = metrics
        .iter()
        .filter_map(|m| {
            Some((
                m["env_steps"].as_f64()?,
                100.0 * m["validation_success"].as_f64()?,
            ))
        })
        .collect();
    let mut success = vec![Series {
        name: name.into(),
        points: smooth(1),
        markers: false,
    }];
    if !validation.is_empty() {
        success.push(Series {
            name: "validation (mean action)".into(),
            points: validation,
            markers: true,
        });
    }
    plot_panels(
        path,
        "env steps",
        &[
            ("train success rate", "success (%)", (0.0, 100.0), success),
            (
                "mean episode reward",
                "reward",
                (r0, r1),
                vec![Series {
                    name: name.into(),
                    points: rewards,
                    markers: false,
                }],
            ),
        ],
    )
}

/// `(env steps, success %)` of every metrics line that logged ended episodes (`success_rate`).
pub fn success_points(metrics: &[serde_json::Value]) -> Vec<(f64, f64)> {
    metrics
        .iter()
        .filter_map(|m| {
            Some((
                m["env_steps"].as_f64()?,
                100.0 * m["success_rate"].as_f64()?,
            ))
        })
        .collect()
}

/// The curve of a distillation run (`unidex vision`) from its `metrics.jsonl` lines: the action loss
/// (log10) of every update and the success of the student-executed training episodes that ended
/// (each logged point over the episodes since the previous one), against env steps.
pub fn distillation_curve(path: &Path, name: &str, metrics: &[serde_json::Value]) -> Result<()> {
    let loss: Vec<(f64, f64)> = metrics
        .iter()
        .filter_map(|m| {
            let (x, l) = (m["env_steps"].as_f64()?, m["loss"].as_f64()?);
            (l > 0.0).then(|| (x, l.log10()))
        })
        .collect();
    let success = success_points(metrics);
    let (l0, l1) = loss
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (l0, l1) = if l0 < l1 { (l0, l1) } else { (-6.0, 0.0) };
    plot_panels(
        path,
        "env steps",
        &[
            (
                "action loss (log10 of the mean squared error to the teacher)",
                "log10 loss",
                (l0, l1),
                vec![Series {
                    name: name.into(),
                    points: loss,
                    markers: false,
                }],
            ),
            (
                "student-executed training episodes",
                "success (%)",
                (0.0, 100.0),
                vec![Series {
                    name: name.into(),
                    points: success,
                    markers: true,
                }],
            ),
        ],
    )
}

/// One group of bars in [`plot_bars`]: its label and one value per series (percent).
#[derive(Clone, Debug, PartialEq)]
pub struct BarGroup {
    /// Label written under the group.
    pub label: String,
    /// One value (0-100 %) per series.
    pub values: Vec<f64>,
}

/// Draws a grouped bar chart of percentages into a PNG at `path`: one group per entry of `groups`
/// (its label under it), one bar per entry of `series` in each group (legend), each bar's value
/// written above it; a value that is not finite draws no bar.
pub fn plot_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    series: &[&str],
    groups: &[BarGroup],
) -> Result<()> {
    let text = register_font();
    // Wide enough for every group's label (about 8 px a character at 14 px) and its bars.
    let per_group = groups
        .iter()
        .map(|g| 8 * g.label.chars().count() + 20)
        .max()
        .unwrap_or(0)
        .max(90 * series.len().max(1));
    let width = (160 + per_group * groups.len()).clamp(640, 4000) as u32;
    let root = BitMapBackend::new(path, (width, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let colors = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    let n = groups.len().max(1) as f64;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(title, ("sans-serif", 20)).y_label_area_size(60);
    }
    // y below 0 holds the group labels.
    let mut chart = b
        .build_cartesian_2d(0.0..n, -14.0..110.0)
        .map_err(|e| plot_err(path, e))?;
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh().x_labels(0);
    if text {
        mesh.y_desc(y_label).y_label_formatter(&|v: &f64| {
            if *v < 0.0 || *v > 100.0 {
                String::new()
            } else {
                format!("{v:.0}")
            }
        });
    } else {
        mesh.y_labels(0);
    }
    mesh.draw().map_err(|e| plot_err(path, e))?;
    let k = series.len().max(1) as f64;
    let w = 0.8 / k;
    for (j, (name, c)) in series.iter().zip(colors.iter().cycle()).enumerate() {
        let c = *c;
        let bars = groups.iter().enumerate().filter_map(|(i, g)| {
            let v = *g.values.get(j).filter(|v| v.is_finite())?;
            let x0 = i as f64 + 0.1 + j as f64 * w;
            Some(Rectangle::new(
                [(x0, 0.0), (x0 + w * 0.9, v)],
                c.mix(0.7).filled(),
            ))
        });
        let drawn = chart.draw_series(bars).map_err(|e| plot_err(path, e))?;
        if text {
            drawn
                .label(name.to_string())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
            let values = groups.iter().enumerate().filter_map(|(i, g)| {
                let v = *g.values.get(j).filter(|v| v.is_finite())?;
                let x = i as f64 + 0.1 + (j as f64 + 0.1) * w;
                Some(Text::new(
                    format!("{v:.0}"),
                    (x, v + 6.0),
                    ("sans-serif", 13),
                ))
            });
            chart.draw_series(values).map_err(|e| plot_err(path, e))?;
        }
    }
    if text {
        let labels = groups
            .iter()
            .enumerate()
            .map(|(i, g)| Text::new(g.label.clone(), (i as f64 + 0.1, -4.0), ("sans-serif", 14)));
        chart.draw_series(labels).map_err(|e| plot_err(path, e))?;
        if series.len() > 1 {
            draw_legend(&mut chart, path)?;
        }
    }
    root.present().map_err(|e| plot_err(path, e))?;
    Ok(())
}
