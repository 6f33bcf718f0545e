//! Closed-loop figures: outputs against their references, inputs as staircases.
//!
//! [`plot`] draws a [`Trace`] the way a control engineer reads a closed loop:
//!
//! * one panel per output `y_i`, solid, against its reference `r_i` (dashed; a
//!   staircase unless the trajectory ramps linearly), with finite output bounds
//!   as thin horizontal lines;
//! * one panel per input `u_i`, drawn as the zero-order hold it is (`u(k)` holds
//!   from `t_k` to `t_{k+1}`), with finite input bounds;
//! * steps whose controller status is not 0 marked with small triangles at the
//!   foot of the input panels (orange: usable but not optimal, red: error);
//! * time in seconds on the x axis when the problem has a sample time, else the
//!   step index.
//!
//! At most [`MAX_PANELS`] panels are stacked; signals beyond that share the last
//! output or input panel, which says so in its title. The file type follows the
//! extension: `.svg` or `.png`. Text is laid out (and, in PNGs, rasterised) with
//! the DejaVu Sans font compiled into the binary, so no system font is needed.
//! Non-finite samples are left out as gaps; nothing in the trace can panic.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::problem::{Interpolate, Problem};
use crate::trace::Trace;

/// Most panels stacked in one figure; further signals share the last panel.
pub const MAX_PANELS: usize = 8;

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family the font is registered under; plotters' default family.
const FAMILY: &str = "sans-serif";

const WIDTH: u32 = 1100;
const TITLE_HEIGHT: u32 = 56;
const PANEL_HEIGHT: u32 = 230;
/// Room on the right of each panel for its legend.
const LEGEND_WIDTH: u32 = 170;
/// Beyond this many samples the output line carries no per-sample dots.
const MAX_DOTS: usize = 120;
/// Plotted magnitudes are clamped to this, so ranges and pixels stay finite.
const CLAMP: f64 = 1e15;

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
];
const REF_COLOR: RGBColor = RGBColor(40, 40, 40);
const BOUND_COLOR: RGBColor = RGBColor(200, 30, 30);
const WARN_COLOR: RGBColor = RGBColor(255, 140, 0);
const FAULT_COLOR: RGBColor = RGBColor(220, 0, 0);

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot plot to {}: {cause}", .path.display())]
pub struct PlotError {
    /// The file that was to be written.
    pub path: PathBuf,
    /// What went wrong.
    pub cause: PlotCause,
}

/// The cause inside a [`PlotError`].
#[derive(Debug, thiserror::Error)]
pub enum PlotCause {
    /// The extension names no supported format.
    #[error("unsupported file extension {0:?}; supported are .svg and .png")]
    UnsupportedExtension(String),
    /// The trace has no rows, so there is nothing to draw.
    #[error("the trace is empty (zero rows)")]
    EmptyTrace,
    /// The problem has neither outputs nor inputs.
    #[error("the problem has no outputs and no inputs to plot")]
    NothingToPlot,
    /// The bundled font was rejected by the text renderer.
    #[error("the bundled font could not be loaded")]
    Font,
    /// The backend failed while drawing or writing the file.
    #[error("{0}")]
    Draw(String),
}

/// The output formats [`plot`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Svg,
    Png,
}

/// Draws the closed loop `trace` of `problem` into `path`, as SVG when the
/// extension is `.svg` and as PNG when it is `.png` (case-insensitive).
///
/// The figure has a title with the problem name, one panel per output (output
/// against reference, output bounds) and one per input (zero-order-hold
/// staircase, input bounds, marks at steps with a non-zero status), stacked
/// over a common time axis. See the [module docs](self) for the details.
///
/// # Errors
///
/// An unsupported extension, an empty trace, a problem with neither outputs
/// nor inputs, or a backend failure (for example an unwritable path); the error
/// names the path.
pub fn plot(problem: &Problem, trace: &Trace, path: &Path) -> Result<(), PlotError> {
    let fail = |cause| PlotError {
        path: path.to_path_buf(),
        cause,
    };
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let format = match ext.as_str() {
        "svg" => Format::Svg,
        "png" => Format::Png,
        _ => return Err(fail(PlotCause::UnsupportedExtension(ext))),
    };
    if trace.rows.is_empty() {
        return Err(fail(PlotCause::EmptyTrace));
    }
    if problem.ny() == 0 && problem.nu() == 0 {
        return Err(fail(PlotCause::NothingToPlot));
    }
    if !register_font() {
        return Err(fail(PlotCause::Font));
    }

    let figure = Figure::new(problem, trace);
    let size = (WIDTH, figure.height());
    let drawn = match format {
        Format::Svg => figure.draw(SVGBackend::new(path, size).into_drawing_area()),
        Format::Png => figure.draw(BitMapBackend::new(path, size).into_drawing_area()),
    };
    drawn.map_err(|e| fail(PlotCause::Draw(e)))
}

/// Registers the bundled font once per process; false when it was rejected.
fn register_font() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok())
}

/// What one panel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Output,
    Input,
}

/// One stacked panel and the signal indices it carries.
struct Panel {
    kind: Kind,
    signals: Vec<usize>,
    /// Some signals were folded into this panel because of [`MAX_PANELS`].
    shared: bool,
}

/// Everything [`plot`] draws, prepared independently of the backend.
struct Figure<'a> {
    problem: &'a Problem,
    trace: &'a Trace,
    /// x coordinate of each row (seconds or step index), always finite.
    xs: Vec<f64>,
    /// Where each row's hold interval ends, always finite and > xs[k].
    x_next: Vec<f64>,
    x_range: (f64, f64),
    time_axis: bool,
    panels: Vec<Panel>,
}

impl<'a> Figure<'a> {
    fn new(problem: &'a Problem, trace: &'a Trace) -> Self {
        let dt = problem.dt.filter(|d| d.is_finite() && *d > 0.0);
        let step = dt.unwrap_or(1.0);
        let xs: Vec<f64> = trace
            .rows
            .iter()
            .map(|row| {
                let x = match dt {
                    Some(_) if row.t.is_finite() => row.t,
                    Some(dt) => row.k as f64 * dt,
                    None => row.k as f64,
                };
                clamp(x)
            })
            .collect();
        let x_next: Vec<f64> = (0..xs.len())
            .map(|k| match xs.get(k + 1) {
                Some(&n) if n > xs[k] => n,
                _ => next_up(xs[k], step),
            })
            .collect();
        let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = x_next.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let x_range = if lo < hi {
            (lo, hi)
        } else {
            (lo, next_up(lo, 1.0))
        };
        Figure {
            problem,
            trace,
            xs,
            x_next,
            x_range,
            time_axis: dt.is_some(),
            panels: layout(problem.ny(), problem.nu()),
        }
    }

    fn height(&self) -> u32 {
        TITLE_HEIGHT + PANEL_HEIGHT * self.panels.len() as u32
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        self.draw_all(&root).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    }

    fn draw_all<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(TITLE_HEIGHT);
        let faults = self.trace.rows.iter().filter(|r| r.status != 0).count();
        let title = format!("{}: closed loop", self.problem.name);
        let steps = self.trace.rows.len();
        let subtitle = format!(
            "{steps} step{}, horizon N = {}{}",
            if steps == 1 { "" } else { "s" },
            self.problem.horizon,
            match faults {
                0 => String::from(", all steps solved"),
                n => format!(", {n} step(s) with status != 0"),
            }
        );
        head.draw(&Text::new(
            title,
            (14, 8),
            (FAMILY, 22).into_font().color(&BLACK),
        ))?;
        head.draw(&Text::new(
            subtitle,
            (14, 34),
            (FAMILY, 14).into_font().color(&RGBColor(90, 90, 90)),
        ))?;

        let areas = body.split_evenly((self.panels.len(), 1));
        let marks_on = if self.problem.nu() > 0 {
            Kind::Input
        } else {
            Kind::Output
        };
        let last = self.panels.len().saturating_sub(1);
        for (i, (panel, area)) in self.panels.iter().zip(areas.iter()).enumerate() {
            self.draw_panel(area, panel, i == last, panel.kind == marks_on)?;
        }
        Ok(())
    }

    /// The finite, clamped sample of signal `i` of `kind` at row `k`.
    fn value(&self, kind: Kind, i: usize, k: usize) -> Option<f64> {
        let row = &self.trace.rows[k];
        let v = match kind {
            Kind::Output => row.y.get(i),
            Kind::Input => row.u.get(i),
        };
        v.copied().filter(|v| v.is_finite()).map(clamp)
    }

    /// The finite, clamped reference r_i(k).
    fn reference(&self, i: usize, k: usize) -> Option<f64> {
        let r = self.trace.rows[k].r.get(i).copied();
        r.filter(|v| v.is_finite()).map(clamp)
    }

    /// The finite bounds of signal `i` of `kind`, lower then upper.
    fn bounds(&self, kind: Kind, i: usize) -> Vec<f64> {
        let group = match kind {
            Kind::Output => self.problem.constraints.y.as_ref(),
            Kind::Input => self.problem.constraints.u.as_ref(),
        };
        let Some(b) = group else {
            return Vec::new();
        };
        [b.min.get(i), b.max.get(i)]
            .into_iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
            .map(clamp)
            .collect()
    }

    fn ramped_reference(&self) -> bool {
        self.problem
            .trajectory
            .as_ref()
            .is_some_and(|t| t.interpolate == Interpolate::Linear)
    }

    /// Polyline segments through the samples, broken at missing values.
    fn line(&self, sample: impl Fn(usize) -> Option<f64>) -> Vec<Vec<(f64, f64)>> {
        let mut segments = vec![Vec::new()];
        for (k, &x) in self.xs.iter().enumerate() {
            match (sample(k), segments.last_mut()) {
                (Some(v), Some(s)) => s.push((x, v)),
                (Some(v), None) => segments.push(vec![(x, v)]),
                (None, _) => segments.push(Vec::new()),
            }
        }
        segments.retain(|s| !s.is_empty());
        segments
    }

    /// Zero-order-hold staircase segments, broken at missing values.
    fn staircase(&self, sample: impl Fn(usize) -> Option<f64>) -> Vec<Vec<(f64, f64)>> {
        let mut segments = vec![Vec::new()];
        for (k, (&x, &xn)) in self.xs.iter().zip(&self.x_next).enumerate() {
            match sample(k) {
                Some(v) => {
                    if let Some(s) = segments.last_mut() {
                        s.push((x, v));
                        s.push((xn, v));
                    }
                }
                None => segments.push(Vec::new()),
            }
        }
        segments.retain(|s| !s.is_empty());
        segments
    }

    fn panel_title(&self, panel: &Panel) -> String {
        let (what, sym) = match panel.kind {
            Kind::Output => ("output", "y"),
            Kind::Input => ("input", "u"),
        };
        match panel.signals.as_slice() {
            [i] => format!("{what} {sym}{i}"),
            [first, .., last] if panel.shared => {
                format!(
                    "{what}s {sym}{first}..{sym}{last} (shared axes: more than {MAX_PANELS} panels)"
                )
            }
            _ => format!("{what}s"),
        }
    }

    fn y_range(&self, panel: &Panel) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let mut take = |v: f64| {
            lo = lo.min(v);
            hi = hi.max(v);
        };
        for &i in &panel.signals {
            for k in 0..self.xs.len() {
                self.value(panel.kind, i, k).map(&mut take);
                if panel.kind == Kind::Output {
                    self.reference(i, k).map(&mut take);
                }
            }
            self.bounds(panel.kind, i).into_iter().for_each(&mut take);
        }
        padded(lo, hi)
    }

    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        panel: &Panel,
        bottom: bool,
        marks: bool,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (y_lo, y_hi) = self.y_range(panel);
        let (x_lo, x_hi) = self.x_range;
        let mut chart = ChartBuilder::on(area)
            .caption(self.panel_title(panel), (FAMILY, 15))
            .margin_top(4)
            .margin_left(10)
            .margin_right(LEGEND_WIDTH)
            .margin_bottom(4)
            .x_label_area_size(if bottom { 44 } else { 26 })
            .y_label_area_size(76)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;

        let x_desc = if self.time_axis { "time [s]" } else { "step k" };
        let y_desc = match (panel.kind, panel.signals.as_slice()) {
            (Kind::Output, [i]) => format!("y{i}"),
            (Kind::Input, [i]) => format!("u{i}"),
            (Kind::Output, _) => String::from("y"),
            (Kind::Input, _) => String::from("u"),
        };
        self.draw_fault_bands(&mut chart, y_lo, y_hi)?;
        let span = y_hi - y_lo;
        let y_fmt = move |v: &f64| tick(snap_zero(*v, span));
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(y_desc)
            .x_labels(12)
            .y_labels(6)
            .light_line_style(RGBColor(240, 240, 240))
            .bold_line_style(RGBColor(218, 218, 218))
            .axis_style(RGBColor(90, 90, 90))
            .axis_desc_style((FAMILY, 15))
            .label_style((FAMILY, 13))
            .y_label_formatter(&y_fmt)
            .x_label_formatter(&|v| tick(*v));
        if bottom {
            mesh.x_desc(x_desc);
        }
        mesh.draw()?;

        let mut legend = Vec::new();
        let bounds = self.draw_bounds(&mut chart, panel)?;
        let single = panel.signals.len() == 1;
        for (n, &i) in panel.signals.iter().enumerate() {
            let offset = if panel.kind == Kind::Input { 1 } else { 0 };
            let color = PALETTE[(n + offset) % PALETTE.len()];
            match panel.kind {
                Kind::Output => self.draw_output(&mut chart, i, color, single, &mut legend)?,
                Kind::Input => self.draw_input(&mut chart, i, color, &mut legend)?,
            }
        }
        legend.extend(bounds);
        if marks {
            self.draw_status(&mut chart, y_lo, y_hi, &mut legend)?;
        }

        // The legend sits in the margin right of the plotting area.
        let (plot_x, plot_y) = chart.plotting_area().get_base_pixel();
        let (base_x, base_y) = area.get_base_pixel();
        let plot_w = chart.plotting_area().dim_in_pixel().0 as i32;
        let plot_h = chart.plotting_area().dim_in_pixel().1 as i32;
        draw_legend(
            area,
            (plot_x - base_x + plot_w + 10, plot_y - base_y),
            plot_h,
            &legend,
        )
    }

    fn draw_output<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        single: bool,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let ref_color = if single { REF_COLOR } else { color };
        let reference = if self.ramped_reference() {
            self.line(|k| self.reference(i, k))
        } else {
            self.staircase(|k| self.reference(i, k))
        };
        let ref_style = ref_color.stroke_width(2);
        chart.draw_series(
            reference
                .into_iter()
                .map(|s| DashedPathElement::new(s, 8, 5, ref_style)),
        )?;

        let style = color.stroke_width(2);
        let segments = self.line(|k| self.value(Kind::Output, i, k));
        let dots: Vec<(f64, f64)> = if self.xs.len() <= MAX_DOTS {
            segments.iter().flatten().copied().collect()
        } else {
            Vec::new()
        };
        chart.draw_series(segments.into_iter().map(|s| PathElement::new(s, style)))?;
        chart.draw_series(dots.into_iter().map(|p| Circle::new(p, 2, color.filled())))?;
        legend.push(Entry::Line(format!("y{i} (output)"), style));
        legend.push(Entry::Dashed(format!("r{i} (reference)"), ref_style));
        Ok(())
    }

    fn draw_input<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let style = color.stroke_width(2);
        let segments = self.staircase(|k| self.value(Kind::Input, i, k));
        chart.draw_series(segments.into_iter().map(|s| PathElement::new(s, style)))?;
        legend.push(Entry::Line(format!("u{i} (held)"), style));
        Ok(())
    }

    /// Thin horizontal lines at the finite bounds of the panel's signals; the
    /// legend entry when there were any.
    fn draw_bounds<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        panel: &Panel,
    ) -> Result<Option<Entry>, DrawingAreaErrorKind<DB::ErrorType>> {
        let bounds: Vec<f64> = panel
            .signals
            .iter()
            .flat_map(|&i| self.bounds(panel.kind, i))
            .collect();
        if bounds.is_empty() {
            return Ok(None);
        }
        let (x_lo, x_hi) = self.x_range;
        let style = BOUND_COLOR.stroke_width(1);
        chart.draw_series(
            bounds
                .into_iter()
                .map(|b| PathElement::new(vec![(x_lo, b), (x_hi, b)], style)),
        )?;
        let sym = if panel.kind == Kind::Output { "y" } else { "u" };
        let label = match panel.signals.as_slice() {
            [i] => format!("{sym}{i} bounds"),
            _ => format!("{sym} bounds"),
        };
        Ok(Some(Entry::Line(label, style)))
    }

    /// The rows with a non-zero status: (x, x_next, status > 0).
    fn faults(&self) -> impl Iterator<Item = (f64, f64, bool)> + '_ {
        self.trace
            .rows
            .iter()
            .zip(self.xs.iter().zip(&self.x_next))
            .filter(|(r, _)| r.status != 0)
            .map(|(r, (&x, &xn))| (x, xn, r.status > 0))
    }

    /// Faint vertical bands over the hold intervals of faulty steps.
    fn draw_fault_bands<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        y_lo: f64,
        y_hi: f64,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        chart.draw_series(self.faults().map(|(x, xn, warn)| {
            let color = if warn { WARN_COLOR } else { FAULT_COLOR };
            Rectangle::new([(x, y_lo), (xn, y_hi)], color.mix(0.10).filled())
        }))?;
        Ok(())
    }

    /// Triangles at the foot of the panel under each faulty step.
    fn draw_status<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        y_lo: f64,
        y_hi: f64,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let y = y_lo + 0.05 * (y_hi - y_lo);
        for (warn, color, label) in [
            (true, WARN_COLOR, "status > 0 (inexact)"),
            (false, FAULT_COLOR, "status < 0 (error)"),
        ] {
            let at: Vec<(f64, f64)> = self
                .faults()
                .filter(|f| f.2 == warn)
                .map(|(x, _, _)| (x, y))
                .collect();
            if at.is_empty() {
                continue;
            }
            chart.draw_series(
                at.into_iter()
                    .map(|p| TriangleMarker::new(p, 5, color.filled())),
            )?;
            legend.push(Entry::Mark(label.to_string(), color));
        }
        Ok(())
    }
}

/// One line of a panel legend.
enum Entry {
    /// A solid line sample.
    Line(String, ShapeStyle),
    /// A dashed line sample.
    Dashed(String, ShapeStyle),
    /// A filled triangle.
    Mark(String, RGBColor),
}

/// Draws the legend entries in a bordered box with its top left at `at`
/// (panel pixels), with as many lines as fit in `height`.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x0, y0): (i32, i32),
    height: i32,
    entries: &[Entry],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    const LINE: i32 = 18;
    const PAD: i32 = 6;
    if entries.is_empty() {
        return Ok(());
    }
    let fit = ((height - 2 * PAD) / LINE).max(1) as usize;
    let shown = if entries.len() > fit {
        fit - 1
    } else {
        entries.len()
    };
    let lines = if entries.len() > fit { fit } else { shown } as i32;
    let w = LEGEND_WIDTH as i32 - 16;
    let h = lines * LINE + 2 * PAD;
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + w, y0 + h)],
        WHITE.filled(),
    ))?;
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + w, y0 + h)],
        RGBColor(190, 190, 190),
    ))?;
    let font = (FAMILY, 13).into_font().color(&BLACK);
    for (n, entry) in entries.iter().take(shown).enumerate() {
        let y = y0 + PAD + n as i32 * LINE + LINE / 2;
        let (sx, tx) = (x0 + PAD, x0 + PAD + 30);
        let label = match entry {
            Entry::Line(label, style) => {
                area.draw(&PathElement::new(vec![(sx, y), (sx + 24, y)], *style))?;
                label
            }
            Entry::Dashed(label, style) => {
                area.draw(&DashedPathElement::new(
                    vec![(sx, y), (sx + 24, y)],
                    6,
                    3,
                    *style,
                ))?;
                label
            }
            Entry::Mark(label, color) => {
                area.draw(&TriangleMarker::new((sx + 12, y), 5, color.filled()))?;
                label
            }
        };
        area.draw(&Text::new(
            label.as_str(),
            (tx, y),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    if entries.len() > fit {
        let y = y0 + PAD + shown as i32 * LINE + LINE / 2;
        area.draw(&Text::new(
            format!("... {} more", entries.len() - shown),
            (x0 + PAD + 30, y),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

/// The chart type every panel draws into.
type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Assigns outputs and inputs to at most [`MAX_PANELS`] panels: one each while
/// they fit, else the last output and/or input panel carries the rest.
fn layout(ny: usize, nu: usize) -> Vec<Panel> {
    let half = MAX_PANELS / 2;
    let mut yp = ny.min(MAX_PANELS - nu.min(half));
    let up = nu.min(MAX_PANELS - yp);
    yp = yp.min(MAX_PANELS - up);
    let group = |kind, n: usize, panels: usize| -> Vec<Panel> {
        (0..panels)
            .map(|p| {
                let shared = p + 1 == panels && n > panels;
                let signals = if shared { (p..n).collect() } else { vec![p] };
                Panel {
                    kind,
                    signals,
                    shared,
                }
            })
            .collect()
    };
    let mut panels = group(Kind::Output, ny, yp);
    panels.extend(group(Kind::Input, nu, up));
    panels
}

/// Clamps a finite value into [-CLAMP, CLAMP].
fn clamp(v: f64) -> f64 {
    v.clamp(-CLAMP, CLAMP)
}

/// x + step, but strictly above x even where step is lost to rounding.
fn next_up(x: f64, step: f64) -> f64 {
    let n = x + step;
    if n > x {
        n
    } else {
        x + x.abs().max(1.0) * 1e-6
    }
}

/// A padded, never empty y range around [lo, hi] (which may be empty or a point).
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return (-1.0, 1.0);
    }
    let mid = 0.5 * (lo + hi);
    let span = hi - lo;
    if span <= 1e-9 * mid.abs().max(1.0) {
        let half = (0.1 * mid.abs()).max(1.0);
        return (mid - half, mid + half);
    }
    let pad = 0.08 * span;
    (lo - pad, hi + pad)
}

/// A short tick label: no trailing zeros, scientific for extreme magnitudes.
/// A tick value that is zero up to the rounding of the axis arithmetic (relative to
/// the axis span) shows as 0, not as `-1.39e-17`.
fn snap_zero(v: f64, span: f64) -> f64 {
    if v.abs() <= 1e-9 * span.abs() { 0.0 } else { v }
}

fn tick(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        String::from("0")
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::{
        Bounds, Codegen, Constraints, Scalar, Simulation, Soft, Terminal, Trajectory,
    };
    use crate::trace::TraceRow;
    use nalgebra::{DMatrix, DVector};

    /// A first-order speed loop: x+ = 0.9 x + 0.1 u, y = x, |u| <= 1.5, y <= 1.1.
    fn problem(dt: Option<f64>) -> Problem {
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        let v = |x: f64| DVector::from_element(1, x);
        Problem {
            name: String::from("speed_loop"),
            dt,
            continuous: false,
            a: m(0.9),
            b: m(0.1),
            c: m(1.0),
            d: m(0.0),
            q: m(1.0),
            r: m(0.1),
            s: m(0.0),
            p: m(1.0),
            p_is_dare: false,
            k_lqr: m(-2.0),
            ssto_map: DMatrix::from_column_slice(2, 1, &[1.0, 1.0]),
            ssto_full: DMatrix::from_column_slice(2, 2, &[0.0, -10.0, 1.0, 1.0]),
            estimator: None,
            measured: None,
            horizon: 10,
            constraints: Constraints {
                u: Some(Bounds {
                    min: v(-1.5),
                    max: v(1.5),
                }),
                du: None,
                x: None,
                x_poly: None,
                y: Some(Bounds {
                    min: v(f64::NEG_INFINITY),
                    max: v(1.1),
                }),
                terminal: Terminal::None,
                soft: Soft::default(),
            },
            trajectory: Some(Trajectory {
                points: vec![v(0.0), v(1.0), v(0.4)],
                starts: vec![0, 5, 30],
                interpolate: Interpolate::Step,
                preview: false,
            }),
            simulation: Simulation {
                x0: v(0.0),
                u_prev: v(0.0),
                steps: 50,
                plant_a: m(0.9),
                plant_b: m(0.1),
                input_disturbance: None,
                output_disturbance: None,
                measured: None,
            },
            codegen: Codegen {
                scalar: Scalar::F64,
                max_iter: 50,
            },
        }
    }

    /// A closed loop of `problem` under a saturated proportional-integral law,
    /// with a few non-zero statuses.
    fn trace(problem: &Problem, steps: u64) -> Trace {
        let dt = problem.dt.unwrap_or(1.0);
        let (mut x, mut integral) = (0.0_f64, 0.0_f64);
        let rows = (0..steps)
            .map(|k| {
                let r = problem.reference_at(k)[0];
                let e = r - x;
                integral += e;
                let u = (6.0 * e + 0.6 * integral).clamp(-1.5, 1.5);
                let row = TraceRow {
                    k,
                    t: k as f64 * dt,
                    x: DVector::from_element(1, x),
                    u: DVector::from_element(1, u),
                    y: DVector::from_element(1, x),
                    r: DVector::from_element(1, r),
                    v: DVector::zeros(0),
                    estimate: None,
                    status: match k {
                        7 => 1,
                        33 => -2,
                        _ => 0,
                    },
                    iterations: 5,
                };
                x = 0.9 * x + 0.1 * u;
                row
            })
            .collect();
        Trace { rows }
    }

    /// A fresh, empty folder under the system temp dir.
    fn temp_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "mpc-codegen-plot-{tag}-{}-{:?}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn plot_ok(problem: &Problem, trace: &Trace, path: &Path) -> Vec<u8> {
        plot(problem, trace, path).unwrap();
        let bytes = std::fs::read(path).unwrap();
        assert!(
            bytes.len() > 1000,
            "{} is only {} bytes",
            path.display(),
            bytes.len()
        );
        bytes
    }

    #[test]
    fn svg_has_labels_and_title() {
        let dir = temp_dir("svg");
        let p = problem(Some(0.1));
        let svg = plot_ok(&p, &trace(&p, 50), &dir.join("loop.svg"));
        let svg = String::from_utf8(svg).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
        for text in [
            "time [s]",
            "speed_loop",
            "y0",
            "u0",
            "r0 (reference)",
            "u0 bounds",
        ] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn png_has_magic() {
        let dir = temp_dir("png");
        let p = problem(Some(0.1));
        let png = plot_ok(&p, &trace(&p, 50), &dir.join("loop.PNG"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn step_axis_without_dt() {
        let dir = temp_dir("steps");
        let p = problem(None);
        let svg = plot_ok(&p, &trace(&p, 40), &dir.join("loop.svg"));
        let svg = String::from_utf8(svg).unwrap();
        assert!(svg.contains("step k") && !svg.contains("time [s]"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn degenerate_traces_do_not_panic() {
        let dir = temp_dir("degenerate");
        let p = problem(Some(0.1));
        // One row, constant signals.
        let one = trace(&p, 1);
        plot_ok(&p, &one, &dir.join("one.svg"));
        plot_ok(&p, &one, &dir.join("one.png"));
        // Non-finite values everywhere, mismatched lengths, huge numbers.
        let mut bad = trace(&p, 20);
        for (k, row) in bad.rows.iter_mut().enumerate() {
            match k % 5 {
                0 => row.y[0] = f64::NAN,
                1 => row.u[0] = f64::INFINITY,
                2 => row.r = DVector::zeros(0),
                3 => row.t = f64::NAN,
                _ => row.y[0] = 1e300,
            }
        }
        plot_ok(&p, &bad, &dir.join("bad.png"));
        // All non-finite.
        let mut nan = trace(&p, 10);
        for row in &mut nan.rows {
            row.u[0] = f64::NAN;
            row.y[0] = f64::NEG_INFINITY;
            row.r[0] = f64::NAN;
        }
        let mut q = problem(Some(f64::NAN));
        q.constraints.u = None;
        plot_ok(&q, &nan, &dir.join("nan.svg"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn many_signals_share_the_last_panels() {
        assert_eq!(layout(1, 1).len(), 2);
        let l = layout(12, 3);
        assert_eq!(l.len(), MAX_PANELS);
        assert_eq!(l.iter().filter(|p| p.kind == Kind::Input).count(), 3);
        let out: usize = l
            .iter()
            .filter(|p| p.kind == Kind::Output)
            .map(|p| p.signals.len())
            .sum();
        assert_eq!(out, 12);
        let l = layout(10, 10);
        assert_eq!(l.len(), MAX_PANELS);
        assert_eq!(l.iter().map(|p| p.signals.len()).sum::<usize>(), 20);
        assert!(l[3].shared && l[7].shared);
        assert_eq!(layout(0, 3).len(), 3);

        let (p, t) = many();
        let dir = temp_dir("many");
        let svg = plot_ok(&p, &t, &dir.join("many.svg"));
        assert!(String::from_utf8(svg).unwrap().contains("shared axes"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// A 3-output, 10-input problem, which needs shared input axes.
    fn many() -> (Problem, Trace) {
        let mut p = problem(Some(0.1));
        p.c = DMatrix::from_element(3, 1, 1.0);
        p.d = DMatrix::zeros(3, 10);
        p.b = DMatrix::from_element(1, 10, 0.01);
        p.constraints.y = None;
        let mut t = trace(&problem(Some(0.1)), 30);
        for row in &mut t.rows {
            row.y = DVector::from_fn(3, |i, _| row.x[0] * (i + 1) as f64);
            row.r = DVector::from_fn(3, |i, _| (i + 1) as f64);
            row.u = DVector::from_fn(10, |i, _| row.u[0] / (i + 1) as f64);
        }
        (p, t)
    }

    #[test]
    fn errors_name_the_path_and_cause() {
        let dir = temp_dir("errors");
        let p = problem(Some(0.1));
        let t = trace(&p, 5);
        let path = dir.join("loop.pdf");
        let e = plot(&p, &t, &path).unwrap_err();
        assert!(matches!(e.cause, PlotCause::UnsupportedExtension(_)));
        let msg = e.to_string();
        assert!(
            msg.contains("loop.pdf") && msg.contains(".svg") && msg.contains(".png"),
            "{msg}"
        );
        assert!(matches!(
            plot(&p, &t, &dir.join("noext")).unwrap_err().cause,
            PlotCause::UnsupportedExtension(_)
        ));

        let e = plot(&p, &Trace::default(), &dir.join("empty.svg")).unwrap_err();
        assert!(matches!(e.cause, PlotCause::EmptyTrace));
        assert!(e.to_string().contains("empty.svg"), "{e}");
        assert!(!dir.join("empty.svg").exists());

        let e = plot(&p, &t, &dir.join("missing").join("x.png")).unwrap_err();
        assert!(matches!(e.cause, PlotCause::Draw(_)), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// Writes the sample figures to `MPC_PLOT_SAMPLES` for a person to look at.
    #[test]
    fn samples_for_review() {
        let Some(dir) = std::env::var_os("MPC_PLOT_SAMPLES") else {
            return;
        };
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = problem(Some(0.1));
        let t = trace(&p, 50);
        plot(&p, &t, &dir.join("speed_loop.png")).unwrap();
        plot(&p, &t, &dir.join("speed_loop.svg")).unwrap();
        plot(&p, &trace(&p, 1), &dir.join("one_row.png")).unwrap();
        let q = problem(None);
        plot(&q, &trace(&q, 50), &dir.join("steps.png")).unwrap();
        let (p, t) = many();
        plot(&p, &t, &dir.join("many.png")).unwrap();
    }
}
