//! PNG figures of the campaign (plotters, bitmap backend).
//!
//! Text is drawn with DejaVu Sans, compiled into the binary (`supervisor/assets/DejaVuSans.ttf`,
//! its licence beside it) and given to plotters' pure-Rust `ab_glyph` renderer: plotting needs
//! no installed font and the build no system library (fontconfig, freetype).

use antiskid_pipeline::Run;
use plotters::prelude::*;
use std::path::Path;

const WHEEL_COLOURS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40)];

type Series = (String, RGBColor, Vec<(f64, f64)>);

/// The one font of every figure, as the family `sans-serif` the figures name.
static SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Draw a figure of `size` pixels with `draw` and write it to `path` as a PNG (the font
/// registered once per process; the pixels encoded by the `png` crate, not the `image` crate
/// plotters would bring with its file backend).
fn figure(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), String> {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, SANS).is_ok());
    if !ok {
        return Err("the figures' font (assets/DejaVuSans.ttf) could not be read".into());
    }
    let mut pixels = vec![255u8; size.0 as usize * size.1 as usize * 3];
    draw(BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area())?;
    write_png(path, size, &pixels).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// RGB pixels, 8 bits a channel, as a PNG file.
fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> Result<(), Box<dyn std::error::Error>> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut png = png::Encoder::new(file, w, h);
    png.set_color(png::ColorType::Rgb);
    png.set_depth(png::BitDepth::Eight);
    let mut writer = png.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn bounds(series: &[Series]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, pts) in series {
        for &(x, y) in pts {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !(x1 > x0) {
        x1 = x0 + 1.0;
    }
    if !(y1 > y0) {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    (x0, x1, y0 - pad, y1 + pad)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    ylabel: &str,
    series: &[Series],
    y_range: Option<(f64, f64)>,
    wheels: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let (x0, x1, mut y0, mut y1) = bounds(series);
    if let Some((a, b)) = y_range {
        y0 = a;
        y1 = b;
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().x_desc("t (s)").y_desc(ylabel).draw().map_err(err)?;
    for (j, (name, colour, pts)) in series.iter().enumerate() {
        let c = *colour;
        // the four wheels of a symmetric stop coincide: drawn widest first, each shows as a band
        let width = if wheels && j < 4 { [4, 3, 2, 1][j] } else { 1 };
        // values beyond a fixed axis run along its edge (plotters does not clip a line to the
        // plotting area: it would cross into the panel below)
        let inside = move |(x, y): (f64, f64)| (x, y.clamp(y0, y1));
        let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.1.is_finite()).map(inside).collect();
        // a wide polyline gets mitred joins, which at a sharp transient spike far beyond the
        // data: wide lines are drawn segment by segment
        let style = c.stroke_width(width);
        let drawn = if width > 1 {
            chart.draw_series(pts.windows(2).map(|w| PathElement::new(vec![w[0], w[1]], style)))
        } else {
            chart.draw_series(LineSeries::new(pts.iter().copied(), style))
        };
        drawn
            .map_err(err)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    Ok(())
}

/// Speed, slip per wheel, torque per wheel and the surface (true and identified) over time:
/// the layout of the paper's Figs. 8–12, 15 and 16; the wheels in four colours (widest first, so
/// that wheels which coincide all show), and under them the slip around each surface change
/// (−0.1 to +0.6 s, up to four changes), where the transients the controllers differ in last a
/// few hundredths of a second.
pub fn run_figure(path: &Path, title: &str, run: &Run) -> Result<(), String> {
    figure(path, (1200, 1850), |root| {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(40);
        top.titled(title, ("sans-serif", 26)).map_err(err)?;
        let (rest, zoom) = rest.split_vertically(1480);
        let areas = rest.split_evenly((4, 1));
        let t: Vec<f64> = run.rows.iter().map(|r| r.t).collect();
        let col = |f: &dyn Fn(&antiskid_pipeline::Row) -> f64| {
            t.iter().zip(&run.rows).map(|(&t, r)| (t, f(r))).collect::<Vec<_>>()
        };
        panel(&areas[0], "ground speed", "v (m/s)", &[("v".into(), BLACK, col(&|r| r.v))], None, false)?;
        let mut slip: Vec<Series> = (0..4)
            .map(|i| (antiskid_model::WHEEL_NAMES[i].to_string(), WHEEL_COLOURS[i], col(&|r| r.slip[i])))
            .collect();
        // on a split runway the two gears have their own optimal slip
        let split = run.rows.iter().any(|r| r.wheel_surface[0] != r.wheel_surface[3]);
        if split {
            slip.push(("optimal slip, left".into(), BLACK, col(&|r| r.optimal_slip[0])));
            slip.push(("optimal slip, right".into(), RGBColor(120, 120, 120), col(&|r| r.optimal_slip[3])));
        } else {
            slip.push(("optimal slip".into(), BLACK, col(&|r| r.optimal_slip[0])));
        }
        let peak = run.rows.iter().flat_map(|r| r.slip).fold(0.15_f64, f64::max).min(1.05);
        panel(&areas[1], "wheel slip", "slip", &slip, Some((-0.01, peak)), true)?;
        let torque: Vec<Series> = (0..4)
            .map(|i| (antiskid_model::WHEEL_NAMES[i].to_string(), WHEEL_COLOURS[i], col(&|r| r.torque[i] / 1000.0)))
            .collect();
        panel(&areas[2], "brake torque", "T (kN·m)", &torque, None, true)?;
        let names =
            run.surface_names.iter().enumerate().map(|(i, n)| format!("{i} = {n}")).collect::<Vec<_>>().join(", ");
        panel(
            &areas[3],
            &format!("runway surface index ({names})"),
            "surface",
            &if split {
                vec![
                    ("true, left".into(), BLACK, col(&|r| r.wheel_surface[0] as f64)),
                    ("true, right".into(), RGBColor(120, 120, 120), col(&|r| r.wheel_surface[3] as f64 - 0.05)),
                    (
                        "controller's, left".into(),
                        RGBColor(214, 39, 40),
                        col(&|r| r.runway.wheels[0].surface as f64 + 0.05),
                    ),
                    (
                        "controller's, right".into(),
                        RGBColor(31, 119, 180),
                        col(&|r| r.runway.wheels[3].surface as f64 + 0.1),
                    ),
                ]
            } else {
                vec![
                    ("true".into(), BLACK, col(&|r| r.surface as f64)),
                    ("identified".into(), RGBColor(214, 39, 40), col(&|r| r.identified as f64 + 0.05)),
                ]
            },
            Some((-0.3, run.surface_names.len() as f64 - 0.7)),
            false,
        )?;
        // the surface changes under any wheel
        let changes: Vec<f64> =
            run.rows.windows(2).filter(|w| w[1].wheel_surface != w[0].wheel_surface).map(|w| w[1].t).take(4).collect();
        if !changes.is_empty() {
            for (&tc, area) in changes.iter().zip(zoom.split_evenly((1, changes.len())).iter()) {
                let near = |pts: &Vec<(f64, f64)>| {
                    pts.iter().copied().filter(|p| p.0 >= tc - 0.1 && p.0 <= tc + 0.6).collect()
                };
                let window: Vec<Series> = slip.iter().map(|(n, c, pts)| (n.clone(), *c, near(pts))).collect();
                let top = window.iter().flat_map(|s| s.2.iter().map(|p| p.1)).fold(0.15_f64, f64::max).min(1.05);
                panel(
                    area,
                    &format!("slip around the change at {tc:.2} s"),
                    "slip",
                    &window,
                    Some((-0.01, top)),
                    true,
                )?;
            }
        }
        root.present().map_err(err)
    })
}

/// The measurement noise of a noisy run (the paper's Fig. 14): the relative ground-speed error
/// injected (the raw slip-estimation error), the slip-estimation error left after the estimator
/// (observer), and the error of the estimated wheel deceleration against the true mean
/// deceleration over each period, wheel lo. `scale` is `r / (g Δt)`.
pub fn noise_figure(path: &Path, title: &str, run: &Run, scale: f64) -> Result<(), String> {
    figure(path, (1200, 800), |root| {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(40);
        top.titled(title, ("sans-serif", 26)).map_err(err)?;
        let areas = rest.split_evenly((2, 1));
        // the slip error the noise makes before the estimator: through the ground speed (sensor
        // model) or added to the estimate (the paper's model)
        let raw: Vec<(f64, f64)> = run
            .rows
            .iter()
            .map(|r| (r.t, -(1.0 - r.slip[0]) * r.noise.ground_speed_rel + r.noise.estimate.slip[0]))
            .collect();
        let slip_err: Vec<(f64, f64)> = run.rows.iter().map(|r| (r.t, r.estimate.slip[0] - r.slip[0])).collect();
        let eta_err: Vec<(f64, f64)> = run
            .rows
            .windows(2)
            .map(|w| (w[1].t, w[1].estimate.eta[0] - (w[0].omega[0] - w[1].omega[0]) * scale))
            .collect();
        panel(
            &areas[0],
            "slip estimation error (wheel lo)",
            "Δλ",
            &[
                ("raw: the noise's slip error".into(), RGBColor(180, 180, 180), raw),
                ("after the estimator".into(), RGBColor(31, 119, 180), slip_err),
            ],
            None,
            false,
        )?;
        panel(
            &areas[1],
            "wheel deceleration error (wheel lo)",
            "Δη",
            &[("η error".into(), RGBColor(214, 39, 40), eta_err)],
            None,
            false,
        )?;
        root.present().map_err(err)
    })
}

/// A value axis for [`bars`] that shows the differences between the bars: from one spread (the
/// largest value less the smallest, at least 0.05) below the smallest to one above the largest,
/// room for the labels; not from zero, where a 0.2 pp difference between 99.9 % bars would be
/// one pixel.
pub fn bar_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let spread = (hi - lo).max(0.05);
    (lo - spread, hi + spread)
}

/// Bars of a value per run (the paper's Figs. 13 and 17), on the axis `y_range` (see
/// [`bar_range`]).
pub fn bars(
    path: &Path,
    title: &str,
    ylabel: &str,
    items: &[(String, f64)],
    y_range: (f64, f64),
) -> Result<(), String> {
    figure(path, (1200, 700), |root| {
        root.fill(&WHITE).map_err(err)?;
        let n = items.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n as f64, y_range.0..y_range.1)
            .map_err(err)?;
        chart.configure_mesh().disable_x_mesh().x_labels(0).y_desc(ylabel).draw().map_err(err)?;
        for (i, (label, v)) in items.iter().enumerate() {
            let x = i as f64;
            let colour = WHEEL_COLOURS[i % 4];
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.15, y_range.0), (x + 0.85, v.min(y_range.1))],
                    colour.filled(),
                )))
                .map_err(err)?;
            let top = v.min(y_range.1);
            let span = y_range.1 - y_range.0;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{v:.2}"),
                    (x + 0.15, top + 0.045 * span),
                    ("sans-serif", 16),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (x + 0.15, top + 0.09 * span),
                    ("sans-serif", 13),
                )))
                .map_err(err)?;
        }
        root.present().map_err(err)
    })
}

/// `antiskid run --profile`: the latency distribution of each hop, stage and the end-to-end
/// loop (CDFs, log time axis), and the end-to-end latency over the stop with the surface
/// changes marked.
pub fn latency_figure(path: &Path, title: &str, p: &crate::profile::Profile) -> Result<(), String> {
    figure(path, (1200, 1100), |root| {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(40);
        top.titled(title, ("sans-serif", 26)).map_err(err)?;
        let (a, b) = rest.split_vertically(560);
        let colours = [
            RGBColor(31, 119, 180),
            RGBColor(174, 199, 232),
            RGBColor(255, 127, 14),
            RGBColor(255, 187, 120),
            RGBColor(44, 160, 44),
            RGBColor(152, 223, 138),
            RGBColor(214, 39, 40),
            BLACK,
            RGBColor(148, 103, 189),
        ];
        let curves: Vec<(usize, Vec<(f64, f64)>)> =
            (0..crate::profile::NAMES.len()).map(|i| (i, p.cdf(i))).filter(|c| !c.1.is_empty()).collect();
        let xmax = curves.iter().flat_map(|c| c.1.iter().map(|q| q.0)).fold(10.0_f64, f64::max) * 1.2;
        let mut chart = ChartBuilder::on(&a)
            .caption("latency distribution (CDF)", ("sans-serif", 20))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((0.5_f64..xmax).log_scale(), 0.0_f64..1.0)
            .map_err(err)?;
        chart.configure_mesh().x_desc("latency (µs, log)").y_desc("fraction of steps").draw().map_err(err)?;
        for (i, pts) in curves {
            let c = colours[i];
            chart
                .draw_series(LineSeries::new(pts.into_iter().map(|(x, y)| (x.max(0.5), y)), c.stroke_width(2)))
                .map_err(err)?
                .label(crate::profile::NAMES[i])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;

        let t1 = p.series.last().map_or(1.0, |s| s.0).max(0.1);
        let ymax = p.series.iter().map(|s| s.1).fold(100.0_f64, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(&b)
            .caption(
                "end-to-end latency (sensor published → torque received) over the stop; surface changes dashed",
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, 0.0..ymax)
            .map_err(err)?;
        chart.configure_mesh().x_desc("t (s)").y_desc("µs").draw().map_err(err)?;
        chart.draw_series(p.series.iter().map(|&(t, v)| Circle::new((t, v), 1, BLACK.filled()))).map_err(err)?;
        for &t in &p.changes {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(t, 0.0), (t, ymax)],
                    6,
                    4,
                    RGBColor(214, 39, 40).stroke_width(2),
                ))
                .map_err(err)?;
        }
        root.present().map_err(err)
    })
}

/// One controller's figures across the scenarios of a suite.
pub struct SuiteSeries {
    pub name: String,
    /// Efficiency minus the causal reference's, per scenario (pp).
    pub gap_pp: Vec<f64>,
    /// Lock events beyond the reference's, per scenario.
    pub avoidable: Vec<u32>,
}

/// The stress suite's figure: per scenario, one panel per controller of its efficiency gap to
/// the causal reference (each on its own scale, so that a gap of tenths of a point shows beside
/// one of tens; the −0.5 pp target dashed), then the avoidable lock events of all controllers
/// (grouped bars); scenario names under the bottom panel.
pub fn suite_figure(path: &Path, title: &str, scenarios: &[String], series: &[SuiteSeries]) -> Result<(), String> {
    let n = scenarios.len().max(1);
    let width = (60 * n as u32 + 160).max(900);
    let k = series.len().max(1);
    let gap_h = 220 * k as u32;
    figure(path, (width, gap_h + 520), |root| {
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 24)).map_err(err)?;
        let (top, bottom) = root.split_vertically(gap_h);
        let bar = 0.8 / k as f64;
        for (j, (s, area)) in series.iter().zip(top.split_evenly((k, 1))).enumerate() {
            let colour = WHEEL_COLOURS[j % 4];
            let finite = || s.gap_pp.iter().copied().filter(|g| g.is_finite());
            let floor = finite().fold(-1.0, f64::min) * 1.15;
            let ceil = finite().fold(0.2, f64::max) * 1.15;
            let mut chart = ChartBuilder::on(&area)
                .caption(format!("{}: efficiency − reference (pp)", s.name), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(4)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..n as f64, floor..ceil)
                .map_err(err)?;
            chart.configure_mesh().disable_x_mesh().x_labels(0).y_labels(5).draw().map_err(err)?;
            chart
                .draw_series(DashedLineSeries::new(vec![(0.0, -0.5), (n as f64, -0.5)], 8, 5, BLACK.stroke_width(1)))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), (n as f64, 0.0)],
                    BLACK.stroke_width(1),
                )))
                .map_err(err)?;
            chart
                .draw_series(s.gap_pp.iter().enumerate().filter(|(_, g)| g.is_finite()).map(|(i, &g)| {
                    let x = i as f64 + 0.2;
                    Rectangle::new([(x, g.min(0.0)), (x + 0.6, g.max(0.0))], colour.filled())
                }))
                .map_err(err)?;
        }
        let most = series.iter().flat_map(|s| s.avoidable.iter().copied()).max().unwrap_or(0).max(1) as f64;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(200)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n as f64, 0.0..most * 1.1)
            .map_err(err)?;
        chart.configure_mesh().disable_x_mesh().x_labels(0).y_desc("avoidable lock events").draw().map_err(err)?;
        for (j, s) in series.iter().enumerate() {
            let colour = WHEEL_COLOURS[j % 4];
            chart
                .draw_series(s.avoidable.iter().enumerate().map(|(i, &a)| {
                    let x = i as f64 + 0.1 + bar * j as f64;
                    Rectangle::new([(x, 0.0), (x + bar, f64::from(a))], colour.filled())
                }))
                .map_err(err)?
                .label(s.name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
        // the scenario names, rotated, in the x label area (pixel positions of the bottom panel:
        // margin 12 and y label area 70 on the left, margin 12 on the right)
        let style = TextStyle::from(("sans-serif", 14).into_font()).transform(FontTransform::Rotate90);
        let (w, h) = bottom.dim_in_pixel();
        let (left, right) = (82.0, f64::from(w) - 12.0);
        let y = h as i32 - 12 - 200 + 8;
        for (i, name) in scenarios.iter().enumerate() {
            let x = left + (i as f64 + 0.5) / n as f64 * (right - left);
            bottom.draw(&Text::new(name.clone(), (x as i32 + 6, y), style.clone())).map_err(err)?;
        }
        root.present().map_err(err)
    })
}

/// A series of points `(x, mean, lo, hi)` drawn as a line with error bars.
pub type IntervalSeries = (String, Vec<(f64, f64, f64, f64)>);

/// Panels of means with their intervals against `x` (the noise study: drop against level).
pub fn interval_figure(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    panels: &[(String, Vec<IntervalSeries>)],
) -> Result<(), String> {
    figure(path, (1200, 900), |root| {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(40);
        top.titled(title, ("sans-serif", 26)).map_err(err)?;
        let cols = 2;
        let rows = panels.len().div_ceil(cols).max(1);
        let areas = rest.split_evenly((rows, cols));
        for ((name, series), area) in panels.iter().zip(areas.iter()) {
            let pts = series.iter().flat_map(|s| s.1.iter());
            let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 0.0_f64, f64::NEG_INFINITY);
            for &(x, _, lo, hi) in pts {
                x0 = x0.min(x);
                x1 = x1.max(x);
                if lo.is_finite() && hi.is_finite() {
                    y0 = y0.min(lo);
                    y1 = y1.max(hi);
                }
            }
            if !(x1 > x0) {
                x1 = x0 + 1.0;
            }
            if !(y1 > y0) {
                y1 = y0 + 1.0;
            }
            let pad = 0.05 * (y1 - y0);
            let mut chart = ChartBuilder::on(area)
                .caption(name, ("sans-serif", 20))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(64)
                .build_cartesian_2d((x0 - 0.2)..(x1 + 0.2), (y0 - pad)..(y1 + pad))
                .map_err(err)?;
            chart.configure_mesh().x_desc(xlabel).y_desc(ylabel).draw().map_err(err)?;
            for (k, (label, pts)) in series.iter().enumerate() {
                let c = WHEEL_COLOURS[k % WHEEL_COLOURS.len()];
                // the series side by side so their bars do not hide each other
                let dx = 0.04 * (k as f64 - 1.0);
                chart
                    .draw_series(LineSeries::new(pts.iter().map(|p| (p.0 + dx, p.1)), c.stroke_width(2)))
                    .map_err(err)?
                    .label(label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
                chart
                    .draw_series(
                        pts.iter()
                            .filter(|p| p.2.is_finite() && p.3.is_finite())
                            .map(|p| ErrorBar::new_vertical(p.0 + dx, p.2, p.1, p.3, c.filled(), 8)),
                    )
                    .map_err(err)?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)
    })
}

/// The Monte Carlo figure: each stop's efficiency gap to the causal reference against the
/// smallest optimal slip on its runway, its initial speed and its valve lag (one point a stop;
/// failing stops in red), and the dashed p99 target.
pub fn montecarlo_figure(
    path: &Path,
    plan: &crate::montecarlo::Plan,
    cases: &[crate::montecarlo::Case],
) -> Result<(), String> {
    use crate::montecarlo::report::{P99_GAP_PP, WORST_GAP_PP};
    type Axis = (&'static str, fn(&crate::montecarlo::Case) -> f64);
    let axes: [Axis; 3] = [
        ("smallest optimal slip on the runway", |c| c.draw.optimal_slip_min),
        ("initial speed (m/s)", |c| c.draw.initial_speed_mps),
        ("valve lag (ms)", |c| c.draw.valve_lag_s * 1e3),
    ];
    let gaps = || cases.iter().map(|c| c.outcome.gap_pp).filter(|g| g.is_finite());
    let y0 = gaps().fold(-0.1, f64::min);
    let y1 = gaps().fold(WORST_GAP_PP, f64::max);
    let pad = 0.05 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    figure(path, (1500, 520), |root| {
        root.fill(&WHITE).map_err(err)?;
        let title = format!(
            "Monte Carlo, {} stops of seed {} ({}): efficiency gap to the causal reference",
            cases.len(),
            plan.seed,
            plan.controller
        );
        let root = root.titled(&title, ("sans-serif", 22)).map_err(err)?;
        for ((xlabel, x), area) in axes.iter().zip(root.split_evenly((1, 3))) {
            let xs = || cases.iter().map(x).filter(|v| v.is_finite());
            let (x0, mut x1) = (xs().fold(f64::INFINITY, f64::min), xs().fold(f64::NEG_INFINITY, f64::max));
            let x0 = if x0.is_finite() { x0 } else { 0.0 };
            if !(x1 > x0) {
                x1 = x0 + 1.0;
            }
            let mut chart = ChartBuilder::on(&area)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err)?;
            chart.configure_mesh().x_desc(*xlabel).y_desc("gap (pp below the reference)").draw().map_err(err)?;
            for (limit, style) in [(P99_GAP_PP, BLACK.stroke_width(1)), (WORST_GAP_PP, RED.stroke_width(1))] {
                chart.draw_series(DashedLineSeries::new(vec![(x0, limit), (x1, limit)], 8, 5, style)).map_err(err)?;
            }
            for fails in [false, true] {
                let colour = if fails { RGBColor(214, 39, 40) } else { RGBColor(31, 119, 180) };
                chart
                    .draw_series(cases.iter().filter(|c| c.fails() == fails && c.outcome.gap_pp.is_finite()).map(|c| {
                        Circle::new((x(c), c.outcome.gap_pp.clamp(y0, y1)), if fails { 4 } else { 2 }, colour.filled())
                    }))
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)
    })
}
