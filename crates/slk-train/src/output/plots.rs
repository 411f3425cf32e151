//! PNG plots of the report (plotters, bitmap back end, text through ab_glyph with the DejaVu
//! Sans font committed under `assets/`, so no system font library is needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::experiment::{Method, UnitResult};
use crate::output::write_atomic;
use crate::output::{Report, controller_label, paper_nrmse};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn font() {
    REGISTER.call_once(|| {
        // The committed font is a valid TrueType file; a failure here would be a packaging bug.
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .ok()
            .expect("DejaVu Sans parses");
    });
}

/// Colours for series the palette does not name (in order of appearance).
const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The one colour of a method, a method's controller or a floor in every figure (series
/// named `method` or `method / controller`, as the figures name them): the proposed method's
/// controllers in blues and oranges, its other readings in light blue and teal, the
/// individual baseline green, the shared one purple, DMDc brown, persistence grey, the
/// reference black, the oracle pink. `None` for a name it does not know.
fn palette(name: &str) -> Option<RGBColor> {
    let name = name.trim_end_matches(" †");
    Some(match name {
        "proposed" | "proposed / latent-mpc" => RGBColor(31, 119, 180),
        "proposed / decoded-mpc" => RGBColor(255, 127, 14),
        "proposed / decoded-lqr" => RGBColor(214, 39, 40),
        "proposed / oracle-lqr" => RGBColor(227, 119, 194),
        "proposed-per-system" => RGBColor(158, 202, 225),
        "proposed-reference" => RGBColor(23, 190, 207),
        "individual" => RGBColor(44, 160, 44),
        "individual on all data" => RGBColor(20, 90, 20),
        "shared" => RGBColor(148, 103, 189),
        "dmdc" | "dmdc / dmdc-mpc" | "full-state dmdc-mpc" => RGBColor(140, 86, 75),
        // The fleet's latent loops: the proposed decoded MPC's orange, lighter at d = 4.
        "d2 decoded-mpc" => RGBColor(255, 127, 14),
        "d4 decoded-mpc" => RGBColor(253, 190, 133),
        "d2 decoded-lqr" => RGBColor(214, 39, 40),
        "d4 decoded-lqr" => RGBColor(252, 146, 114),
        "persistence" => RGBColor(127, 127, 127),
        "reference" => RGBColor(0, 0, 0),
        _ => return None,
    })
}

/// The colours of `names` in order: the palette's, and for names it does not know the
/// fallback colours not already taken, in order.
fn colours_of<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<RGBColor> {
    let names: Vec<&str> = names.into_iter().collect();
    let taken: Vec<RGBColor> = names.iter().filter_map(|n| palette(n)).collect();
    let mut spare = COLOURS.iter().copied().filter(|c| !taken.contains(c)).cycle();
    names.iter().map(|n| palette(n).unwrap_or_else(|| spare.next().unwrap_or(COLOURS[7]))).collect()
}

const W: u32 = 960;
const H: u32 = 540;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Plot { path: path.to_path_buf(), message: e.to_string() }
}

/// Renders into an RGB buffer and writes the PNG atomically.
fn render(
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    font();
    let mut buf = vec![0u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        draw(&root)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, &image_png(&buf))
}

/// Encodes the RGB buffer as PNG.
fn image_png(rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, W, H);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Best);
    let mut w = enc.write_header().expect("writing into a Vec cannot fail");
    w.write_image_data(rgb).expect("the buffer has W × H × 3 bytes");
    w.finish().expect("writing into a Vec cannot fail");
    out
}

/// The value axis of a bar chart.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scale {
    /// Logarithmic, over the data's decades.
    Log,
    /// Linear from 0 to a little above the largest value.
    Linear,
    /// Linear over [0, 1] (scores), whatever the data.
    Unit,
}

/// Width of the legend panel right of a chart.
const LEGEND_W: u32 = 250;

/// A legend in its own panel: a swatch and the name of each entry, top down.
fn legend(
    path: &Path,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    entries: &[(String, RGBColor, bool)],
) -> Result<()> {
    for (i, (name, c, line)) in entries.iter().enumerate() {
        let y = 48 + 20 * i as i32;
        let swatch: Box<dyn Fn() -> Result<()>> = if *line {
            Box::new(|| {
                area.draw(&PathElement::new([(6, y), (22, y)], c.stroke_width(3)))
                    .map_err(|e| plot_err(path, e))
            })
        } else {
            Box::new(|| {
                area.draw(&Rectangle::new([(6, y - 6), (20, y + 6)], c.filled()))
                    .map_err(|e| plot_err(path, e))
            })
        };
        swatch()?;
        area.draw(&Text::new(name.clone(), (28, y - 8), ("sans-serif", 14)))
            .map_err(|e| plot_err(path, e))?;
    }
    Ok(())
}

/// Grouped bars: one group per label, one bar per series; `None` values are left out.
/// `marks` draws a dashed level across the chart in a series' colour (the paper's values).
fn grouped_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &Series,
    scale: Scale,
    marks: &[(usize, f64)],
) -> Result<()> {
    let colours = colours_of(series.iter().map(|s| s.0.as_str()));
    render(path, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND_W);
        let mut entries: Vec<(String, RGBColor, bool)> =
            series.iter().zip(&colours).map(|(s, &c)| (s.0.clone(), c, false)).collect();
        entries
            .extend(marks.iter().map(|&(i, v)| (format!("paper ≈ {v} ({})", series[i].0), colours[i], true)));
        legend(path, &side, &entries)?;
        let vals: Vec<f64> = series
            .iter()
            .flat_map(|s| s.1.iter().flatten().copied())
            .chain(marks.iter().map(|m| m.1))
            .filter(|v| v.is_finite())
            .collect();
        let hi = vals.iter().copied().fold(0.0f64, f64::max).max(1e-9);
        let lo = vals.iter().copied().filter(|v| *v > 0.0).fold(hi, f64::min);
        let n = groups.len() as f64;
        let k = series.len().max(1) as f64;
        let bar = 0.8 / k;
        let mut chart_builder = ChartBuilder::on(&plot);
        chart_builder
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70);
        if scale == Scale::Log {
            let (y0, y1) = (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil()));
            let mut chart = chart_builder
                .build_cartesian_2d(0.0..n, (y0..y1).log_scale())
                .map_err(|e| plot_err(path, e))?;
            mesh(path, &mut chart, groups, y_label)?;
            draw_bars(path, &mut chart, series, &colours, bar, y0)?;
            draw_marks(path, &mut chart, marks, &colours, n)
        } else {
            let top = if scale == Scale::Unit { 1.0 } else { hi * 1.1 };
            let mut chart =
                chart_builder.build_cartesian_2d(0.0..n, 0.0..top).map_err(|e| plot_err(path, e))?;
            mesh(path, &mut chart, groups, y_label)?;
            draw_bars(path, &mut chart, series, &colours, bar, 0.0)?;
            draw_marks(path, &mut chart, marks, &colours, n)
        }
    })
}

/// Dashed levels across the whole chart, each in its series' colour.
fn draw_marks<'a, Y>(
    path: &Path,
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    marks: &[(usize, f64)],
    colours: &[RGBColor],
    n: f64,
) -> Result<()>
where
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>,
{
    for &(i, v) in marks {
        let c = colours[i];
        let dashes = (0..(n * 20.0) as usize).step_by(2).map(|j| {
            let x = j as f64 / 20.0;
            PathElement::new([(x, v), ((x + 0.05).min(n), v)], c.stroke_width(2))
        });
        chart.draw_series(dashes).map_err(|e| plot_err(path, e))?;
    }
    Ok(())
}

/// The axes of a grouped bar chart, the group labels under the group centres.
fn mesh<'a, Y>(
    path: &Path,
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    groups: &[String],
    y_label: &str,
) -> Result<()>
where
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    let label = |x: &f64| {
        let i = x.floor() as usize;
        if (x - x.floor() - 0.5).abs() < 1e-6 && i < groups.len() { groups[i].clone() } else { String::new() }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups.len() * 2 + 1)
        .x_label_formatter(&label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))
}

type Series = [(String, Vec<Option<f64>>)];

fn draw_bars<'a, Y>(
    path: &Path,
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    series: &Series,
    colours: &[RGBColor],
    bar: f64,
    floor: f64,
) -> Result<()>
where
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>,
{
    for (si, ((_, v), &c)) in series.iter().zip(colours).enumerate() {
        let rects = v.iter().enumerate().filter_map(|(gi, y)| {
            let y = (*y)?;
            if !y.is_finite() {
                return None;
            }
            let x0 = gi as f64 + 0.1 + si as f64 * bar;
            Some(Rectangle::new([(x0, floor), (x0 + bar * 0.95, y.max(floor))], c.filled()))
        });
        chart.draw_series(rects).map_err(|e| plot_err(path, e))?;
    }
    Ok(())
}

/// Writes every plot of `report` (and the recorded episodes of `first`) into `dir`.
pub fn write_plots(dir: &Path, report: &Report, first: Option<&UnitResult>) -> Result<Vec<String>> {
    crate::output::create_dir(dir)?;
    let mut written = Vec::new();
    for cell in &report.cells {
        let tag = format!("d{}_snr{}_goal{}", cell.latent_dim, cell.snr_db, cell.goal);
        let groups: Vec<String> = cell.systems.iter().map(|s| format!("system {}", s.system)).collect();
        written.push(fig2(dir, cell, &tag, &groups)?);
        written.push(fig3(dir, cell, &tag, &groups)?);
        written.push(fig4(dir, report, cell, &tag, &groups)?);
    }
    for e in &report.efficiency {
        let name = format!("efficiency_{}.png", e.tag());
        efficiency_plot(&dir.join(&name), e)?;
        written.push(name);
    }
    if let Some(u) = first {
        let name = format!("training_{}.png", u.unit.name());
        training_plot(&dir.join(&name), u)?;
        written.push(name);
        for s in &u.systems {
            let name = format!("episode_system{}.png", s.system);
            episode_plot(&dir.join(&name), u, s)?;
            written.push(name);
        }
    }
    Ok(written)
}

/// Fig. 2: one-step NRMSE per method and system, the paper's values dashed (15 dB only).
fn fig2(dir: &Path, cell: &crate::output::Cell, tag: &str, groups: &[String]) -> Result<String> {
    // Fig. 2: one-step NRMSE per method.
    let series: Vec<(String, Vec<Option<f64>>)> = Method::ALL
        .iter()
        .filter(|m| cell.systems[0].nrmse.iter().any(|n| n.method == **m))
        .map(|&m| {
            let v = cell
                .systems
                .iter()
                // A diverged rollout has no bar.
                .map(|s| {
                    s.nrmse.iter().find(|n| n.method == m).map(|n| n.values[0].mean).filter(|v| v.is_finite())
                })
                .collect();
            (m.name().to_string(), v)
        })
        .collect();
    let name = format!("nrmse_{tag}.png");
    let methods: Vec<Method> = Method::ALL
        .iter()
        .copied()
        .filter(|m| cell.systems[0].nrmse.iter().any(|n| n.method == *m))
        .collect();
    let marks: Vec<(usize, f64)> = if cell.snr_db == 15.0 {
        methods.iter().enumerate().filter_map(|(i, &m)| Some((i, paper_nrmse(m, cell.latent_dim)?))).collect()
    } else {
        Vec::new()
    };
    grouped_bars(
        &dir.join(&name),
        &format!("Fig. 2: one-step NRMSE, d = {}, {} dB, L5 = {}", cell.latent_dim, cell.snr_db, cell.goal),
        "NRMSE (%), log scale",
        groups,
        &series,
        Scale::Log,
        &marks,
    )?;
    Ok(name)
}

/// Fig. 3: training state packets per method and system.
fn fig3(dir: &Path, cell: &crate::output::Cell, tag: &str, groups: &[String]) -> Result<String> {
    // Fig. 3: training samples.
    let series: Vec<(String, Vec<Option<f64>>)> = [Method::Proposed, Method::Individual, Method::Shared]
        .iter()
        .filter(|m| cell.systems[0].samples.iter().any(|x| x.method == **m))
        .map(|&m| {
            let v = cell
                .systems
                .iter()
                .map(|s| s.samples.iter().find(|x| x.method == m).map(|x| x.attempted.mean))
                .collect();
            (m.name().to_string(), v)
        })
        .collect();
    let name = format!("samples_{tag}.png");
    grouped_bars(
        &dir.join(&name),
        &format!("Fig. 3: training state packets on the uplink, d = {}, {} dB", cell.latent_dim, cell.snr_db),
        "packets sent",
        groups,
        &series,
        Scale::Linear,
        &[],
    )?;
    Ok(name)
}

/// Fig. 4: closed-loop scores on [0, 1] of the config's loop, the reference beside them.
fn fig4(
    dir: &Path,
    report: &Report,
    cell: &crate::output::Cell,
    tag: &str,
    groups: &[String],
) -> Result<String> {
    // Fig. 4: control scores of the proposed models' controllers (the oracle marked †), the
    // full-state floor and the reference, the config's packetised loop; one colour each (the
    // other methods and the M = 1 variants are in the report's tables).
    let (m_loop, track) = (report.config.control.packet_inputs, report.config.control.tracking);
    let combos: Vec<_> = cell.systems[0]
        .control
        .iter()
        .filter(|c| c.packet_inputs == m_loop && c.tracking == track)
        .filter(|c| matches!(c.method, Method::Proposed | Method::Dmdc))
        .map(|c| (c.method, c.controller))
        .collect();
    let mut series: Vec<(String, Vec<Option<f64>>)> = combos
        .iter()
        .map(|&(m, k)| {
            let v = cell
                .systems
                .iter()
                .map(|s| {
                    s.control
                        .iter()
                        .find(|c| {
                            c.method == m
                                && c.controller == k
                                && c.packet_inputs == m_loop
                                && c.tracking == track
                        })
                        .map(|c| c.score.mean)
                })
                .collect();
            (format!("{} / {}", m.name(), controller_label(k)), v)
        })
        .collect();
    series.push((
        "reference".into(),
        cell.systems.iter().map(|s| s.control.first().map(|c| c.reference.mean)).collect(),
    ));
    let name = format!("control_{tag}.png");
    grouped_bars(
        &dir.join(&name),
        &format!(
            "Fig. 4: closed-loop score, d = {}, {} dB, L5 = {}, M = {m_loop}{}",
            cell.latent_dim,
            cell.snr_db,
            cell.goal,
            if track { ", tracking" } else { "" }
        ),
        "score (fraction of the window near the target)",
        groups,
        &series,
        Scale::Unit,
        &[],
    )?;
    Ok(name)
}

/// One recorded episode per system: position and angle of each controller with the rule band.
/// (Over 80 lines on purpose: drawing code, panel by panel, in the order it is drawn.)
fn episode_plot(path: &Path, u: &UnitResult, s: &crate::experiment::SystemResult) -> Result<()> {
    let beta = s.beta;
    // Every system scores over the same window (the plants of a config keep the default).
    let scenario = slk_sim::Scenario::paper(1)?;
    let logs: Vec<(String, &slk_loop::EpisodeLog)> = s
        .control
        .iter()
        .filter(|c| c.method == Method::Proposed || c.method == Method::Dmdc)
        .filter_map(|c| {
            c.summary
                .episode
                .as_ref()
                .map(|e| (format!("{} / {}", c.method.name(), controller_label(c.summary.controller)), e))
        })
        .collect();
    let colours = colours_of(logs.iter().map(|l| l.0.as_str()));
    render(path, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND_W);
        let entries: Vec<(String, RGBColor, bool)> = logs
            .iter()
            .zip(&colours)
            .map(|(l, &c)| (l.0.clone(), c, true))
            .chain(std::iter::once(("rule band (score window)".to_string(), GREEN, false)))
            .collect();
        legend(path, &side, &entries)?;
        let (top, bottom) = plot.split_vertically(H / 2);
        let steps = logs.iter().map(|l| l.1.states.len()).max().unwrap_or(1) as f64;
        // The angle wrapped to (−π, π]; the position clipped to β ± 3 m (said on the axis).
        let wrap = |t: f64| {
            let w = (t + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            if w == -std::f64::consts::PI { std::f64::consts::PI } else { w }
        };
        let value = |idx: usize, x: &[f64; 4]| if idx == 2 { wrap(x[2]) } else { x[0] };
        for (area, idx, band) in [(&top, 0usize, 0.2), (&bottom, 2usize, 0.05)] {
            let centre = if idx == 0 { beta } else { 0.0 };
            let vals: Vec<f64> = logs
                .iter()
                .flat_map(|l| l.1.states.iter().map(move |x| value(idx, x)))
                .filter(|v| v.is_finite())
                .collect();
            let spread = vals.iter().map(|v| (v - centre).abs()).fold(4.0 * band, f64::max);
            let (half, label) = if idx == 0 {
                (spread.min(3.0), "cart position p (m), clipped to β ± 3")
            } else if spread > 0.3 {
                (std::f64::consts::PI, "pole angle θ (rad), wrapped to (−π, π]")
            } else {
                (spread, "pole angle θ (rad)")
            };
            let (lo, hi) = (centre - half * 1.05, centre + half * 1.05);
            let caption = if idx == 0 {
                format!("System {} episode 0, d = {}, {} dB", s.system, u.unit.latent_dim, u.unit.snr_db)
            } else {
                String::new()
            };
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..steps, lo..hi)
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_label_formatter(&|x| format!("{x:.0}"))
                .y_desc(label)
                .x_desc("step k")
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            let (w0, w1) =
                (f64::from(scenario.score.window_start as u32), f64::from(scenario.score.window_end as u32));
            let corners = [(w0, centre - band), (w1, centre + band)];
            chart
                .draw_series([
                    Rectangle::new(corners, GREEN.mix(0.35).filled()),
                    Rectangle::new(corners, GREEN.stroke_width(1)),
                ])
                .map_err(|e| plot_err(path, e))?;
            for ((_, log), &c) in logs.iter().zip(&colours) {
                chart
                    .draw_series(LineSeries::new(
                        log.states.iter().enumerate().map(|(k, x)| (k as f64, value(idx, x).clamp(lo, hi))),
                        c.stroke_width(2),
                    ))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        Ok(())
    })
}

/// One panel of the data-efficiency figure: the share of the target's data on a log axis.
struct Panel<'a> {
    path: &'a Path,
    x0: f64,
    caption: String,
    y_desc: &'static str,
}

impl Panel<'_> {
    /// Lines with their points and horizontal levels over the shares, on the value axis `y`.
    fn draw<Y>(
        &self,
        area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
        y: Y,
        lines: &[(Vec<(f64, f64)>, RGBColor)],
        levels: &[(f64, RGBColor)],
    ) -> Result<()>
    where
        Y: plotters::coord::ranged1d::AsRangedCoord<Value = f64>,
        Y::CoordDescType: plotters::coord::ranged1d::ValueFormatter<f64>,
    {
        let path = self.path;
        let mut chart = ChartBuilder::on(area)
            .caption(&self.caption, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(56)
            .build_cartesian_2d((self.x0..1.0).log_scale(), y)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_labels(6)
            .x_label_formatter(&|x| format!("{:.0} %", 100.0 * x))
            .x_desc("share of the target's data")
            .y_desc(self.y_desc)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (line, c) in lines {
            let pts: Vec<(f64, f64)> = line.iter().copied().filter(|p| p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?;
            chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))
                .map_err(|e| plot_err(path, e))?;
        }
        for &(v, c) in levels.iter().filter(|l| l.0.is_finite()) {
            chart
                .draw_series(LineSeries::new([(self.x0, v), (1.0, v)], c.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?;
        }
        Ok(())
    }
}

/// The data-efficiency curve: one-step NRMSE and the best learned controller's score (means over the target
/// systems) against the share of the target's data, with the individual on all data and
/// the floors as levels. (Over 80 lines on purpose: drawing code, panel by panel.)
fn efficiency_plot(path: &Path, e: &crate::output::EfficiencySummary) -> Result<()> {
    let n = e.curves.len().max(1) as f64;
    let mut shares: Vec<f64> = e
        .curves
        .first()
        .map(|c| c.rows.iter().map(|r| r.fraction).filter(|f| *f < 1.0).collect())
        .unwrap_or_default();
    shares.dedup();
    let mean_at = |m: Method, f: f64, v: &dyn Fn(&crate::output::EfficiencyRow) -> f64| {
        e.curves
            .iter()
            .filter_map(|c| c.rows.iter().find(|r| r.method == m && r.fraction == f).map(v))
            .sum::<f64>()
            / n
    };
    let all_data = |v: &dyn Fn(&crate::output::EfficiencyRow) -> f64| {
        e.curves
            .iter()
            .filter_map(|c| c.rows.iter().rev().find(|r| r.method == Method::Individual).map(v))
            .sum::<f64>()
            / n
    };
    let floors = |v: &dyn Fn(&crate::output::EfficiencyCurve) -> f64| e.curves.iter().map(v).sum::<f64>() / n;
    let [c_prop, c_ind, c_all, c_pers, c_dmdc] =
        ["proposed", "individual", "individual on all data", "persistence", "dmdc"]
            .map(|m| palette(m).expect("in the palette"));
    render(path, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND_W);
        let entries = vec![
            ("proposed (phase 2 on the share)".to_string(), c_prop, true),
            ("individual on the share".to_string(), c_ind, true),
            ("individual on all data".to_string(), c_all, true),
            ("persistence (NRMSE)".to_string(), c_pers, true),
            ("DMDc on all data".to_string(), c_dmdc, true),
            ("means over the target systems".to_string(), WHITE, true),
        ];
        legend(path, &side, &entries)?;
        let (left, right) = plot.split_horizontally((W - LEGEND_W) / 2);
        let x0 = shares.first().copied().unwrap_or(0.01) * 0.8;
        let title = format!("d = {}, {} dB, L5 = {}", e.cell.0, e.cell.1, e.cell.2);
        // NRMSE panel (log-log).
        let nr = |r: &crate::output::EfficiencyRow| r.nrmse;
        let p_line: Vec<(f64, f64)> =
            shares.iter().map(|&f| (f, mean_at(Method::Proposed, f, &nr))).collect();
        let i_line: Vec<(f64, f64)> =
            shares.iter().map(|&f| (f, mean_at(Method::Individual, f, &nr))).collect();
        let levels =
            [(all_data(&nr), c_all), (floors(&|c| c.persistence), c_pers), (floors(&|c| c.dmdc.0), c_dmdc)];
        let vals: Vec<f64> = p_line
            .iter()
            .chain(&i_line)
            .map(|p| p.1)
            .chain(levels.iter().map(|l| l.0))
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        let hi = vals.iter().copied().fold(1e-6, f64::max);
        let lo = vals.iter().copied().fold(hi, f64::min);
        let panel = Panel { path, x0, caption: format!("One-step NRMSE, {title}"), y_desc: "NRMSE (%)" };
        let y = (10f64.powf(lo.log10().floor())..10f64.powf(hi.log10().ceil())).log_scale();
        panel.draw(&left, y, &[(p_line, c_prop), (i_line, c_ind)], &levels)?;
        let sc = |r: &crate::output::EfficiencyRow| r.best_score();
        let lines: Vec<(Vec<(f64, f64)>, RGBColor)> =
            [(Method::Proposed, c_prop), (Method::Individual, c_ind)]
                .into_iter()
                .map(|(m, c)| (shares.iter().map(|&f| (f, mean_at(m, f, &sc))).collect(), c))
                .collect();
        let panel = Panel {
            path,
            x0,
            caption: format!("Best learned controller, {title}"),
            y_desc: "score / reference",
        };
        panel.draw(&right, 0.0..1.0, &lines, &[(all_data(&sc), c_all), (floors(&|c| c.dmdc.1), c_dmdc)])
    })
}

/// The training curves of the unit's first seed: validation loss (solid) and training loss
/// (thin) per epoch of every learned method's last phase, one panel per system.
fn training_plot(path: &Path, u: &UnitResult) -> Result<()> {
    let methods: Vec<Method> = Method::ALL
        .iter()
        .copied()
        .filter(|m| u.systems.iter().any(|s| s.curves.iter().any(|c| c.0 == *m)))
        .collect();
    let colours = colours_of(methods.iter().map(|m| m.name()));
    render(path, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND_W);
        let mut entries: Vec<(String, RGBColor, bool)> =
            methods.iter().zip(&colours).map(|(m, &c)| (m.name().to_string(), c, true)).collect();
        for note in [
            "thick: validation, thin: training",
            "(on the reference system the",
            "proposed curve is phase 1)",
        ] {
            entries.push((note.to_string(), WHITE, true));
        }
        legend(path, &side, &entries)?;
        let n = u.systems.len().max(1);
        let cols = n.min(3);
        let rows = n.div_ceil(cols);
        let panels = plot.split_evenly((rows, cols));
        for (s, area) in u.systems.iter().zip(panels.iter()) {
            let vals: Vec<f64> = s
                .curves
                .iter()
                .flat_map(|(_, c)| c.train.iter().chain(&c.validation).map(|&v| f64::from(v)))
                .filter(|v| v.is_finite() && *v > 0.0)
                .collect();
            let hi = vals.iter().copied().fold(1e-9, f64::max);
            let lo = vals.iter().copied().fold(hi, f64::min);
            let epochs = s.curves.iter().map(|(_, c)| c.validation.len()).max().unwrap_or(1).max(1) as f64;
            let (y0, y1) = (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil()));
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("system {}, d = {}, {} dB", s.system, u.unit.latent_dim, u.unit.snr_db),
                    ("sans-serif", 15),
                )
                .margin(6)
                .x_label_area_size(24)
                .y_label_area_size(52)
                .build_cartesian_2d(0.0..epochs, (y0..y1).log_scale())
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_labels(5)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .x_desc("epoch")
                .y_desc("loss")
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (m, &colour) in methods.iter().zip(&colours) {
                let Some((_, c)) = s.curves.iter().find(|c| c.0 == *m) else { continue };
                for (values, width) in [(&c.validation, 2), (&c.train, 1)] {
                    let points = values
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite() && **v > 0.0)
                        .map(|(e, v)| (e as f64, f64::from(*v)));
                    chart
                        .draw_series(LineSeries::new(points, colour.stroke_width(width)))
                        .map_err(|e| plot_err(path, e))?;
                }
            }
        }
        Ok(())
    })
}

/// The capacity curve of a fleet run: share of plants held against the fleet's size, one
/// colour per loop, one dash per scheduler, the hold bar dashed grey.
pub fn capacity_plot(path: &Path, result: &crate::experiment::FleetResult) -> Result<()> {
    let rows = crate::output::capacity(result);
    let cfg = &result.config;
    let max_n = cfg.max_size().max(1) as f64;
    let names: Vec<String> = cfg.loops.iter().map(|l| l.name()).collect();
    let colours = colours_of(names.iter().map(String::as_str));
    let loop_colour =
        |l: &crate::experiment::FleetLoop| colours[cfg.loops.iter().position(|x| x == l).unwrap_or(0)];
    render(path, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND_W);
        let mut entries: Vec<(String, RGBColor, bool)> =
            cfg.loops.iter().map(|l| (l.name(), loop_colour(l), true)).collect();
        for (j, p) in cfg.policies.iter().enumerate() {
            entries.push((format!("{}: {}", ["solid", "dashed", "dotted"][j % 3], p.name()), BLACK, true));
        }
        entries.push((format!("bar: {:.0} % held", 100.0 * crate::output::FLEET_HOLD_BAR), COLOURS[7], true));
        legend(path, &side, &entries)?;
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                format!("Plants held on one cell ({} slots per frame)", cfg.options.cell.slots),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..max_n * 1.05, 0.0..1.05)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("plants in the cell, N")
            .y_desc("share held")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        let bar = crate::output::FLEET_HOLD_BAR;
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, bar), (max_n * 1.05, bar)],
                6,
                4,
                COLOURS[7].stroke_width(1),
            ))
            .map_err(|e| plot_err(path, e))?;
        for r in &rows {
            let c = loop_colour(&r.fleet_loop);
            let pts: Vec<(f64, f64)> =
                cfg.sizes.iter().map(|&n| n as f64).zip(r.held.iter().copied()).collect();
            let j = cfg.policies.iter().position(|p| *p == r.policy).unwrap_or(0);
            match j % 3 {
                0 => chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2))).map(|_| ()),
                1 => chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 10, 5, c.stroke_width(2)))
                    .map(|_| ()),
                _ => {
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 2, 4, c.stroke_width(2))).map(|_| ())
                }
            }
            .map_err(|e| plot_err(path, e))?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| plot_err(path, e))?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_series_has_its_own_colour_and_unknown_ones_take_free_colours() {
        let named = [
            "proposed / latent-mpc",
            "proposed / decoded-mpc",
            "proposed / decoded-lqr",
            "proposed / oracle-lqr †",
            "proposed-per-system",
            "proposed-reference",
            "individual",
            "individual on all data",
            "shared",
            "dmdc / dmdc-mpc",
            "persistence",
            "reference",
        ];
        let c = colours_of(named);
        for i in 0..c.len() {
            for j in 0..i {
                assert_ne!(c[i], c[j], "{} and {}", named[i], named[j]);
            }
        }
        // The same method or floor has the same colour in every figure.
        assert_eq!(palette("proposed"), palette("proposed / latent-mpc"));
        assert_eq!(palette("dmdc"), palette("full-state dmdc-mpc"));
        assert_eq!(palette("d2 decoded-mpc"), palette("proposed / decoded-mpc"));
        // A name the palette does not know never takes a colour another series of the figure has.
        let mixed = colours_of(["proposed / latent-mpc", "something else", "dmdc / dmdc-mpc", "another"]);
        assert!(
            ![mixed[0], mixed[2]].contains(&mixed[1]) && ![mixed[0], mixed[2], mixed[1]].contains(&mixed[3])
        );
    }

    #[test]
    fn png_has_signature_and_chunks() {
        let rgb = vec![200u8; (super::W * super::H * 3) as usize];
        let png = super::image_png(&rgb);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[12..16], b"IHDR");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
    }
}
