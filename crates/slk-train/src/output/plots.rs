//! PNG plots of the report (plotters, bitmap back end, text through ab_glyph with the DejaVu
//! Sans font committed under `assets/`, so no system font library is needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::experiment::{Method, UnitResult};
use crate::output::write_atomic;
use crate::output::{Report, controller_name};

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

const W: u32 = 960;
const H: u32 = 540;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Plot { path: path.display().to_string(), message: e.to_string() }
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

/// Grouped bars: one group per label, one bar per series; `None` values are left out.
fn grouped_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &Series,
    log: bool,
) -> Result<()> {
    render(path, |root| {
        let vals: Vec<f64> =
            series.iter().flat_map(|s| s.1.iter().flatten().copied()).filter(|v| v.is_finite()).collect();
        let hi = vals.iter().copied().fold(0.0f64, f64::max).max(1e-9);
        let lo = vals.iter().copied().filter(|v| *v > 0.0).fold(hi, f64::min);
        let n = groups.len() as f64;
        let k = series.len().max(1) as f64;
        let bar = 0.8 / k;
        let mut chart_builder = ChartBuilder::on(root);
        chart_builder
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70);
        if log {
            let (y0, y1) = (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil() + 1.0));
            let mut chart = chart_builder
                .build_cartesian_2d(0.0..n, (y0..y1).log_scale())
                .map_err(|e| plot_err(path, e))?;
            mesh(path, &mut chart, groups, y_label)?;
            draw_bars(path, &mut chart, series, bar, y0)
        } else {
            let mut chart =
                chart_builder.build_cartesian_2d(0.0..n, 0.0..hi * 1.7).map_err(|e| plot_err(path, e))?;
            mesh(path, &mut chart, groups, y_label)?;
            draw_bars(path, &mut chart, series, bar, 0.0)
        }
    })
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
    bar: f64,
    floor: f64,
) -> Result<()>
where
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>,
{
    for (si, (name, v)) in series.iter().enumerate() {
        let c = COLOURS[si % COLOURS.len()];
        let rects = v.iter().enumerate().filter_map(|(gi, y)| {
            let y = (*y)?;
            if !y.is_finite() {
                return None;
            }
            let x0 = gi as f64 + 0.1 + si as f64 * bar;
            Some(Rectangle::new([(x0, floor), (x0 + bar * 0.95, y.max(floor))], c.filled()))
        });
        chart
            .draw_series(rects)
            .map_err(|e| plot_err(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))
}

/// Writes every plot of `report` (and the recorded episodes of `first`) into `dir`.
pub fn write_plots(dir: &Path, report: &Report, first: Option<&UnitResult>) -> Result<Vec<String>> {
    crate::output::create_dir(dir)?;
    let mut written = Vec::new();
    for cell in &report.cells {
        let tag = format!("d{}_snr{}_goal{}", cell.latent_dim, cell.snr_db, cell.goal);
        let groups: Vec<String> = cell.systems.iter().map(|s| format!("system {}", s.system)).collect();
        // Fig. 2: one-step NRMSE per method.
        let series: Vec<(String, Vec<Option<f64>>)> = Method::ALL
            .iter()
            .filter(|m| cell.systems[0].nrmse.iter().any(|n| n.method == **m))
            .map(|&m| {
                let v = cell
                    .systems
                    .iter()
                    .map(|s| s.nrmse.iter().find(|n| n.method == m).map(|n| n.values[0].mean))
                    .collect();
                (m.name().to_string(), v)
            })
            .collect();
        let name = format!("nrmse_{tag}.png");
        grouped_bars(
            &dir.join(&name),
            &format!("One-step NRMSE, d = {}, {} dB, L5 = {}", cell.latent_dim, cell.snr_db, cell.goal),
            "NRMSE (%), log scale",
            &groups,
            &series,
            true,
        )?;
        written.push(name);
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
            &format!("Training state packets on the uplink, d = {}, {} dB", cell.latent_dim, cell.snr_db),
            "packets sent",
            &groups,
            &series,
            false,
        )?;
        written.push(name);
        // Fig. 4: control scores.
        let combos: Vec<_> = cell.systems[0].control.iter().map(|c| (c.method, c.controller)).collect();
        let mut series: Vec<(String, Vec<Option<f64>>)> = combos
            .iter()
            .map(|&(m, k)| {
                let v = cell
                    .systems
                    .iter()
                    .map(|s| {
                        s.control.iter().find(|c| c.method == m && c.controller == k).map(|c| c.score.mean)
                    })
                    .collect();
                (format!("{} / {}", m.name(), controller_name(k)), v)
            })
            .collect();
        series.push((
            "reference".into(),
            cell.systems.iter().map(|s| s.control.first().map(|c| c.reference.mean)).collect(),
        ));
        let name = format!("control_{tag}.png");
        grouped_bars(
            &dir.join(&name),
            &format!("Closed-loop score, d = {}, {} dB, L5 = {}", cell.latent_dim, cell.snr_db, cell.goal),
            "score",
            &groups,
            &series,
            false,
        )?;
        written.push(name);
    }
    if let Some(u) = first {
        for s in &u.systems {
            let name = format!("episode_system{}.png", s.system);
            episode_plot(&dir.join(&name), u, s)?;
            written.push(name);
        }
    }
    Ok(written)
}

fn episode_plot(path: &Path, u: &UnitResult, s: &crate::experiment::SystemResult) -> Result<()> {
    let beta = s.beta;
    // Every system scores over the same window (the plants of a config keep the default).
    let scenario = slk_sim::Scenario::paper(1)?;
    let logs: Vec<(String, &crate::eval::EpisodeLog)> = s
        .control
        .iter()
        .filter(|c| c.method == Method::Proposed || c.method == Method::Dmdc)
        .filter_map(|c| {
            c.summary
                .episode
                .as_ref()
                .map(|e| (format!("{} / {}", c.method.name(), controller_name(c.summary.controller)), e))
        })
        .collect();
    render(path, |root| {
        let (top, bottom) = root.split_vertically(H / 2);
        let steps = logs.iter().map(|l| l.1.states.len()).max().unwrap_or(1) as f64;
        for (area, idx, label, band) in
            [(&top, 0usize, "cart position p (m)", 0.2), (&bottom, 2usize, "pole angle θ (rad)", 0.05)]
        {
            let centre = if idx == 0 { beta } else { 0.0 };
            let vals: Vec<f64> = logs
                .iter()
                .flat_map(|l| l.1.states.iter().map(move |x| x[idx]))
                .filter(|v| v.is_finite())
                .collect();
            let lo = vals.iter().copied().fold(centre - 2.0 * band, f64::min).max(centre - 20.0);
            let hi = vals.iter().copied().fold(centre + 2.0 * band, f64::max).min(centre + 20.0);
            let caption = if idx == 0 {
                format!(
                    "System {} episode 0, d = {}, {} dB (rule band shaded)",
                    s.system, u.unit.latent_dim, u.unit.snr_db
                )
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
                .y_desc(label)
                .x_desc("step k")
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            let (w0, w1) =
                (f64::from(scenario.score.window_start as u32), f64::from(scenario.score.window_end as u32));
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(w0, centre - band), (w1, centre + band)],
                    GREEN.mix(0.2).filled(),
                )))
                .map_err(|e| plot_err(path, e))?;
            for (i, (name, log)) in logs.iter().enumerate() {
                let c = COLOURS[i % COLOURS.len()];
                chart
                    .draw_series(LineSeries::new(
                        log.states.iter().enumerate().map(|(k, x)| (k as f64, x[idx].clamp(lo, hi))),
                        c.stroke_width(2),
                    ))
                    .map_err(|e| plot_err(path, e))?
                    .label(name.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 14, y)], c.stroke_width(2)));
            }
            if idx == 0 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 13))
                    .draw()
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn png_has_signature_and_chunks() {
        let rgb = vec![200u8; (super::W * super::H * 3) as usize];
        let png = super::image_png(&rgb);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[12..16], b"IHDR");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
    }
}
