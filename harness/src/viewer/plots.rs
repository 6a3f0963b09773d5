//! The report's plots, drawn with `plotters` into RGB buffers and written as PNG: success per
//! critic with 95 % intervals, and the per-task grid of outcome flips against the baseline.

use std::collections::BTreeMap;
use std::sync::Once;

use plotters::prelude::*;

use crate::report::{Report, SUCCESS_THRESHOLD};

/// The font plots use, registered once per process (plotters keeps a global registry).
fn register(font: &'static [u8]) {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, font).is_err() {
            tracing::warn!("the plot font could not be loaded; plots will have no text");
        }
    });
}

fn encode(buf: &[u8], w: u32, h: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(buf).map_err(|e| e.to_string())?;
    drop(writer);
    Ok(out)
}

fn group_label(report: &Report, agent: &str, critic: &str) -> String {
    let agents: std::collections::BTreeSet<&str> = report.groups.iter().map(|g| g.agent.as_str()).collect();
    if agents.len() > 1 {
        format!("{agent} · {critic}")
    } else {
        critic.to_string()
    }
}

/// Success rate per (agent, critic) with Wilson 95 % error bars, as PNG bytes.
pub fn success_chart(report: &Report, font: &'static [u8]) -> Result<Vec<u8>, String> {
    register(font);
    let n = report.groups.len().max(1);
    let (w, h) = ((160 + 110 * n as u32).clamp(480, 1600), 420u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let labels: Vec<String> = report.groups.iter().map(|g| group_label(report, &g.agent, &g.critic)).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption("Success rate (95% Wilson interval)", ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(50)
            // A segmented `0..k` has k + 1 segments.
            .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..1.0)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc("success")
            .y_label_formatter(&|v| format!("{:.0}%", v * 100.0))
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(|e| e.to_string())?;
        let colour = |privileged: bool, baseline: bool| {
            if privileged {
                RGBColor(160, 160, 160)
            } else if baseline {
                RGBColor(120, 144, 180)
            } else {
                RGBColor(48, 96, 200)
            }
        };
        chart
            .draw_series(report.groups.iter().enumerate().map(|(i, g)| {
                let c = colour(g.critic_privileged, g.vs_baseline.is_none());
                let mut bar = Rectangle::new([(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), g.success_rate)], c.filled());
                bar.set_margin(0, 0, 18, 18);
                bar
            }))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(
                report
                    .groups
                    .iter()
                    .enumerate()
                    .map(|(i, g)| ErrorBar::new_vertical(SegmentValue::CenterOf(i), g.ci95.lo, g.success_rate, g.ci95.hi, BLACK.stroke_width(2), 12)),
            )
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    encode(&buf, w, h)
}

/// Per task, for each critic other than its agent's baseline, how many seeds the critic turned
/// from failure to success (green) or success to failure (red) against the baseline, as PNG bytes.
pub fn flip_grid(report: &Report, font: &'static [u8]) -> Result<Vec<u8>, String> {
    register(font);
    // (task, seed, agent) -> baseline success; then count flips per (task, group).
    let baseline_of: BTreeMap<&str, &str> =
        report.groups.iter().filter_map(|g| g.vs_baseline.as_ref().map(|v| (g.agent.as_str(), v.baseline.as_str()))).collect();
    let mut base: BTreeMap<(&str, u64, &str), bool> = BTreeMap::new();
    for c in report.cells.iter().filter(|c| c.status == crate::report::CellState::Finished) {
        if baseline_of.get(c.agent.as_str()) == Some(&c.critic.as_str()) {
            base.insert((c.task.as_str(), c.seed, c.agent.as_str()), c.score.is_some_and(|s| s >= SUCCESS_THRESHOLD));
        }
    }
    let columns: Vec<(&str, &str)> = report.groups.iter().filter(|g| g.vs_baseline.is_some()).map(|g| (g.agent.as_str(), g.critic.as_str())).collect();
    let mut tasks: Vec<&str> = report.cells.iter().map(|c| c.task.as_str()).collect();
    tasks.sort_unstable();
    tasks.dedup();
    let mut flips: BTreeMap<(&str, usize), (u32, u32)> = BTreeMap::new();
    for c in report.cells.iter().filter(|c| c.status == crate::report::CellState::Finished) {
        let Some(col) = columns.iter().position(|k| *k == (c.agent.as_str(), c.critic.as_str())) else { continue };
        let Some(&b) = base.get(&(c.task.as_str(), c.seed, c.agent.as_str())) else { continue };
        let s = c.score.is_some_and(|s| s >= SUCCESS_THRESHOLD);
        let e = flips.entry((c.task.as_str(), col)).or_default();
        match (b, s) {
            (false, true) => e.0 += 1,
            (true, false) => e.1 += 1,
            _ => {}
        }
    }
    let (label_w, cell_w, cell_h, top) = (220u32, 120u32, 18u32, 70u32);
    let w = (label_w + cell_w * columns.len().max(1) as u32 + 20).max(640);
    let h = top + cell_h * tasks.len().max(1) as u32 + 20;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let title = ("sans-serif", 16).into_font();
        let small = ("sans-serif", 12).into_font();
        root.draw(&Text::new("Flips against the baseline, per task and seed", (10, 8), title.clone())).map_err(|e| e.to_string())?;
        root.draw(&Text::new("green: more failures turned into successes; red: more the other way; yellow: both", (10, 28), small.clone()))
            .map_err(|e| e.to_string())?;
        for (i, (agent, critic)) in columns.iter().enumerate() {
            let x = (label_w + cell_w * i as u32) as i32;
            root.draw(&Text::new(group_label(report, agent, critic), (x + 4, 44), small.clone())).map_err(|e| e.to_string())?;
        }
        for (r, task) in tasks.iter().enumerate() {
            let y = (top + cell_h * r as u32) as i32;
            root.draw(&Text::new(task.to_string(), (10, y + 3), small.clone())).map_err(|e| e.to_string())?;
            for col in 0..columns.len() {
                let x = (label_w + cell_w * col as u32) as i32;
                let (up, down) = flips.get(&(*task, col)).copied().unwrap_or_default();
                let fill = match up.cmp(&down) {
                    std::cmp::Ordering::Greater => RGBColor(80, 170, 90),
                    std::cmp::Ordering::Less => RGBColor(210, 80, 70),
                    std::cmp::Ordering::Equal if up > 0 => RGBColor(230, 190, 80),
                    std::cmp::Ordering::Equal => RGBColor(236, 236, 236),
                };
                root.draw(&Rectangle::new([(x + 1, y + 1), (x + cell_w as i32 - 1, y + cell_h as i32 - 1)], fill.filled())).map_err(|e| e.to_string())?;
                if up + down > 0 {
                    root.draw(&Text::new(format!("+{up} / -{down}"), (x + 6, y + 3), small.clone())).map_err(|e| e.to_string())?;
                }
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    encode(&buf, w, h)
}

/// One line of a [`line_chart`]: its legend name and `(x, y)` points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// Lines over a shared x axis (training curves: loss, reward, KL against the step), as PNG bytes.
pub fn line_chart(title: &str, x_desc: &str, y_desc: &str, series: &[Series], font: &'static [u8]) -> Result<Vec<u8>, String> {
    register(font);
    let (w, h) = (720u32, 420u32);
    let all = series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let palette = [RGBColor(48, 96, 200), RGBColor(214, 96, 48), RGBColor(40, 150, 80), RGBColor(150, 60, 170), RGBColor(120, 120, 120)];
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(|e| e.to_string())?;
        for (i, s) in series.iter().enumerate() {
            let colour = palette[i % palette.len()];
            let points: Vec<(f64, f64)> = s.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
            if points.len() <= 40 {
                chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(|e| e.to_string())?;
            }
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    encode(&buf, w, h)
}
