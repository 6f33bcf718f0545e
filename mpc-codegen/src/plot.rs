//! Closed-loop figures: outputs against their references, estimates against the
//! plant, inputs and measured disturbances as staircases.
//!
//! [`plot`] draws a [`Trace`] the way a control engineer reads a closed loop:
//!
//! * one panel per output `y_i`, solid, against its reference `r_i` (dashed; a
//!   staircase unless the trajectory ramps linearly), with finite output bounds
//!   as thin horizontal lines;
//! * with an estimator (REFERENCE §5), one panel per state the outputs read (a non-zero
//!   column of C): the plant's `x_i` as a wide pale band, the estimate `xhat_i`
//!   dashed over it in the same colour, with finite state bounds; then one panel
//!   with every component of the disturbance estimate `dhat` (titled with the
//!   disturbance model), over the step disturbance the plant was given when the
//!   model describes it exactly (an input step for `disturbance: input`, an output
//!   step for `output`);
//! * with measured disturbances (REFERENCE §5), one panel with every component of `v`,
//!   held over each step as the plant sees it;
//! * one panel per other state with a finite bound in `constraints.x` (the plant's
//!   `x_i` under its bounds), so that every constrained state is seen;
//! * one panel per input `u_i`, drawn as the zero-order hold it is (`u(k)` holds
//!   from `t_k` to `t_{k+1}`), with finite input bounds; where a move bound
//!   (`constraints.du`) binds, the step's riser from `u(k-1)` to `u(k)` is drawn thick
//!   in the bounds' colour;
//! * bounds are drawn over the signals, so a bound that coincides with a reference
//!   stays visible; the spec's names and units (REFERENCE §1 `names`, `units`) label
//!   the panel titles, axes and legends; the title says when the simulated plant
//!   differs from the model;
//! * steps whose controller status is not 0 marked with small triangles at the
//!   foot of the input panels (orange: usable but not optimal, red: error);
//! * time in seconds on the x axis when the problem has a sample time, else the
//!   step index; the subtitle names the unmeasured disturbance steps of the loop.
//!
//! Panels appear only for the data there is: a spec without REFERENCE §5 keys gets
//! exactly the outputs and inputs, and an estimator whose estimate the trace lacks
//! gets no estimate panels. At most [`MAX_PANELS`] panels are stacked; signals
//! beyond that share the last output, state-estimate or input panel, which says so
//! in its title. The file type follows the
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

use nalgebra::DVector;

use crate::problem::{DisturbanceModel, Interpolate, Problem, StepDisturbance};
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
/// Room on the right of each panel for its legend (22 characters of text).
const LEGEND_WIDTH: u32 = 190;
/// Longest legend text, in characters (longer ones, from long signal names, are cut).
const LEGEND_CHARS: usize = 22;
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
const STEADY_COLOR: RGBColor = RGBColor(120, 120, 120);
/// Width of one figure of a [`plot_grid`].
const CELL_WIDTH: u32 = 900;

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
/// against reference, output bounds), with REFERENCE §5 the estimates against the
/// plant and the measured disturbances, and one panel per input (zero-order-hold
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

/// One figure of a [`plot_grid`]: a closed loop with its own title and, per output,
/// the range of admissible steady outputs to mark (empty: none).
#[derive(Debug, Clone)]
pub struct GridCell<'a> {
    /// The problem the loop ran.
    pub problem: &'a Problem,
    /// The closed loop.
    pub trace: &'a Trace,
    /// The figure's title.
    pub title: String,
    /// Per output, (lowest, highest) admissible steady output, drawn as dotted lines
    /// (infinite ends are left out); for example a tracking controller's
    /// `TrackingData::output_range`.
    pub steady_outputs: Vec<(f64, f64)>,
}

/// Draws several closed loops side by side into `path` (SVG or PNG as for [`plot`]):
/// `cells` fill a grid of `columns` columns row by row, each cell the figure [`plot`]
/// draws of its loop (outputs, bounds, inputs, status marks) under the cell's own
/// title, with its admissible steady outputs marked.
///
/// # Errors
///
/// As [`plot`], for any cell; no cells at all or `columns == 0` is
/// [`PlotCause::NothingToPlot`].
pub fn plot_grid(cells: &[GridCell<'_>], columns: usize, path: &Path) -> Result<(), PlotError> {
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
    if cells.is_empty() || columns == 0 {
        return Err(fail(PlotCause::NothingToPlot));
    }
    for cell in cells {
        if cell.trace.rows.is_empty() {
            return Err(fail(PlotCause::EmptyTrace));
        }
        if cell.problem.ny() == 0 && cell.problem.nu() == 0 {
            return Err(fail(PlotCause::NothingToPlot));
        }
    }
    if !register_font() {
        return Err(fail(PlotCause::Font));
    }
    let figures: Vec<Figure> = cells
        .iter()
        .map(|cell| {
            let mut f = Figure::new(cell.problem, cell.trace);
            f.title = Some(cell.title.clone());
            f.steady = cell.steady_outputs.clone();
            f
        })
        .collect();
    let columns = columns.min(figures.len());
    let rows = figures.len().div_ceil(columns);
    let cell_height = figures.iter().map(Figure::height).max().unwrap_or(0);
    let size = (CELL_WIDTH * columns as u32, cell_height * rows as u32);
    let drawn = match format {
        Format::Svg => draw_grid(
            &figures,
            (rows, columns),
            SVGBackend::new(path, size).into_drawing_area(),
        ),
        Format::Png => draw_grid(
            &figures,
            (rows, columns),
            BitMapBackend::new(path, size).into_drawing_area(),
        ),
    };
    drawn.map_err(|e| fail(PlotCause::Draw(e)))
}

/// The figures of [`plot_grid`] in a `rows` × `columns` grid on `root`, row by row.
fn draw_grid<DB: DrawingBackend>(
    figures: &[Figure<'_>],
    (rows, columns): (usize, usize),
    root: DrawingArea<DB, Shift>,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((rows, columns));
    for (figure, area) in figures.iter().zip(&areas) {
        let (area, _) = area.split_vertically(figure.height());
        figure.draw_all(&area).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Registers the bundled font once per process; false when it was rejected.
fn register_font() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok())
}

/// What one panel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Outputs y against their references.
    Output,
    /// Plant states the outputs read against their estimates x̂ (REFERENCE §5).
    Estimate,
    /// Plant states with finite bounds (`constraints.x`) that no estimate panel shows.
    State,
    /// The disturbance estimate d̂ (REFERENCE §5), every component in one panel.
    Disturbance,
    /// The measured disturbance v (REFERENCE §5), every component in one panel.
    Measured,
    /// Inputs u as zero-order-hold staircases.
    Input,
}

impl Kind {
    /// The signal's symbol in titles, legends and axis labels (the CSV's names).
    fn symbol(self) -> &'static str {
        match self {
            Kind::Output => "y",
            Kind::Estimate | Kind::State => "x",
            Kind::Disturbance => "dhat",
            Kind::Measured => "v",
            Kind::Input => "u",
        }
    }

    /// The palette entry of the panel's first signal.
    fn color_offset(self) -> usize {
        match self {
            Kind::Output | Kind::Estimate => 0,
            Kind::Input => 1,
            Kind::State => 2,
            Kind::Disturbance => 2,
            Kind::Measured => 4,
        }
    }
}

/// One stacked panel and the signal indices it carries.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Panel {
    kind: Kind,
    signals: Vec<usize>,
    /// Some signals were folded into this panel because of [`MAX_PANELS`].
    shared: bool,
}

/// The signals a trace has data for, per panel kind: what [`layout`] stacks.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct Contents {
    /// Number of outputs p.
    outputs: usize,
    /// The states the outputs read (a non-zero column of C), when the problem has an
    /// estimator and the trace carries its estimate; else empty.
    estimated: Vec<usize>,
    /// The states with a finite bound in `constraints.x` that `estimated` does not hold.
    constrained: Vec<usize>,
    /// Number of disturbance states nd, when the trace carries the estimate; else 0.
    disturbances: usize,
    /// Number of measured disturbances nv, when the trace carries v; else 0.
    measured: usize,
    /// Number of inputs m.
    inputs: usize,
}

impl Contents {
    fn of(problem: &Problem, trace: &Trace) -> Self {
        let (n, nd, nv) = (problem.nx(), problem.nd(), problem.nv());
        let has_estimate = problem.estimator.is_some()
            && trace
                .rows
                .iter()
                .any(|r| r.estimate.as_ref().is_some_and(|e| e.len() == n + nd));
        let read = (0..problem.c.ncols())
            .filter(|&j| problem.c.column(j).iter().any(|&c| c != 0.0))
            .collect();
        let has_v = nv > 0 && trace.rows.iter().any(|r| r.v.len() == nv);
        let estimated: Vec<usize> = if has_estimate { read } else { Vec::new() };
        let constrained = match &problem.constraints.x {
            Some(b) => (0..n.min(b.min.len()).min(b.max.len()))
                .filter(|&i| b.min[i].is_finite() || b.max[i].is_finite())
                .filter(|i| !estimated.contains(i))
                .collect(),
            None => Vec::new(),
        };
        Contents {
            outputs: problem.ny(),
            estimated,
            constrained,
            disturbances: if has_estimate { nd } else { 0 },
            measured: if has_v { nv } else { 0 },
            inputs: problem.nu(),
        }
    }
}

/// Everything [`plot`] draws, prepared independently of the backend.
struct Figure<'a> {
    problem: &'a Problem,
    trace: &'a Trace,
    /// x coordinate of each row (seconds or step index), always finite.
    xs: Vec<f64>,
    /// Where each row's hold interval ends, always finite and > `xs[k]`.
    x_next: Vec<f64>,
    x_range: (f64, f64),
    /// The sample time, when the x axis is time.
    dt: Option<f64>,
    panels: Vec<Panel>,
    /// The figure's title instead of `<name>: closed loop` ([`plot_grid`]).
    title: Option<String>,
    /// Per output, the range of admissible steady outputs drawn in its panel
    /// ([`plot_grid`]); empty for [`plot`].
    steady: Vec<(f64, f64)>,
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
            dt,
            panels: layout(&Contents::of(problem, trace)),
            title: None,
            steady: Vec::new(),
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
        let title = self.title.clone().unwrap_or_else(|| {
            if self.plant_differs() {
                format!(
                    "{}: closed loop, the plant differs from the model",
                    self.problem.name
                )
            } else {
                format!("{}: closed loop", self.problem.name)
            }
        });
        head.draw(&Text::new(
            title,
            (14, 8),
            (FAMILY, 22).into_font().color(&BLACK),
        ))?;
        head.draw(&Text::new(
            self.subtitle(),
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

    /// Whether the simulated plant (`simulation.plant`) is not the model.
    fn plant_differs(&self) -> bool {
        let (p, sim) = (self.problem, &self.problem.simulation);
        sim.plant_a != p.a || sim.plant_b != p.b
    }

    /// `y0 speed [m/s]`: signal `i` of the group `sym` with the spec's name and unit.
    fn text(&self, sym: &str, i: usize) -> String {
        self.problem.labels.text(sym, i)
    }

    /// Signal `i` of `sym` in a legend: the spec's name (shortened to fit), else `y0`.
    fn tag(&self, sym: &str, i: usize) -> String {
        match self.problem.labels.name(sym, i) {
            Some(name) => crate::spec::error::shorten(name, 16),
            None => format!("{sym}{i}"),
        }
    }

    /// Steps, horizon, solver summary and the unmeasured disturbances of the loop.
    fn subtitle(&self) -> String {
        let faults = self.trace.rows.iter().filter(|r| r.status != 0).count();
        let steps = self.trace.rows.len();
        let mut subtitle = format!(
            "{steps} step{}, horizon N = {}{}",
            if steps == 1 { "" } else { "s" },
            self.problem.horizon,
            match faults {
                0 => String::from(", all steps solved"),
                n => format!(", {n} step(s) with status != 0"),
            }
        );
        let sim = &self.problem.simulation;
        for (what, step) in [
            ("input", &sim.input_disturbance),
            ("output", &sim.output_disturbance),
        ] {
            let Some(step) = step else { continue };
            let value = match step.value.as_slice() {
                [v] => tick(*v),
                vs => {
                    let vs: Vec<String> = vs.iter().map(|v| tick(*v)).collect();
                    format!("[{}]", vs.join(", "))
                }
            };
            let from = match self.dt {
                Some(dt) => format!("t = {} s", tick(step.at as f64 * dt)),
                None => format!("k = {}", step.at),
            };
            subtitle.push_str(&format!(
                "; unmeasured {what} disturbance {value} from {from}"
            ));
        }
        subtitle
    }

    /// The estimate `[x̂; d̂]` of row `k`, when it has the length n + nd.
    fn estimate(&self, k: usize) -> Option<&DVector<f64>> {
        let len = self.problem.nx() + self.problem.nd();
        self.trace.rows[k]
            .estimate
            .as_ref()
            .filter(|e| e.len() == len)
    }

    /// The finite, clamped sample of signal `i` of `kind` at row `k` (for an
    /// estimate panel the plant's state).
    fn value(&self, kind: Kind, i: usize, k: usize) -> Option<f64> {
        let row = &self.trace.rows[k];
        let v = match kind {
            Kind::Output => row.y.get(i).copied(),
            Kind::Input => row.u.get(i).copied(),
            Kind::Estimate | Kind::State => row.x.get(i).copied(),
            Kind::Disturbance => self
                .estimate(k)
                .and_then(|e| e.get(self.problem.nx() + i))
                .copied(),
            Kind::Measured => row.v.get(i).copied(),
        };
        v.filter(|v| v.is_finite()).map(clamp)
    }

    /// The finite, clamped sample of the dashed line drawn with signal `i` of `kind`
    /// at row `k`: the reference r_i, the estimate x̂_i, or the disturbance injected
    /// into the plant that d̂_i estimates.
    fn companion(&self, kind: Kind, i: usize, k: usize) -> Option<f64> {
        let v = match kind {
            Kind::Output => self.trace.rows[k].r.get(i).copied(),
            Kind::Estimate => self.estimate(k).and_then(|e| e.get(i)).copied(),
            Kind::Disturbance => self.injected().and_then(|(_, w)| {
                let on = self.trace.rows[k].k >= w.at;
                w.value.get(i).map(|&v| if on { v } else { 0.0 })
            }),
            Kind::Measured | Kind::Input | Kind::State => None,
        };
        v.filter(|v| v.is_finite()).map(clamp)
    }

    /// The step disturbance of the simulated plant that the disturbance state models
    /// exactly (an input step for `disturbance: input`, an output step for `output`,
    /// the other kind absent), with its symbol; `None` when there is no such step.
    fn injected(&self) -> Option<(&'static str, &StepDisturbance)> {
        let est = self.problem.estimator.as_ref()?;
        let sim = &self.problem.simulation;
        let (sym, step, other) = match est.model {
            DisturbanceModel::Input => ("w_u", &sim.input_disturbance, &sim.output_disturbance),
            DisturbanceModel::Output => ("w_y", &sim.output_disturbance, &sim.input_disturbance),
            DisturbanceModel::None | DisturbanceModel::Explicit => return None,
        };
        let step = step.as_ref().filter(|s| s.value.len() == est.nd())?;
        other.is_none().then_some((sym, step))
    }

    /// The finite bounds of signal `i` of `kind`, lower then upper.
    fn bounds(&self, kind: Kind, i: usize) -> Vec<f64> {
        let group = match kind {
            Kind::Output => self.problem.constraints.y.as_ref(),
            Kind::Input => self.problem.constraints.u.as_ref(),
            Kind::Estimate | Kind::State => self.problem.constraints.x.as_ref(),
            Kind::Disturbance | Kind::Measured => None,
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
        let sym = panel.kind.symbol();
        let shared = format!("(shared axes: more than {MAX_PANELS} panels)");
        match (panel.kind, panel.signals.as_slice()) {
            (Kind::Output | Kind::Input, signals) => {
                let what = if panel.kind == Kind::Output {
                    "output"
                } else {
                    "input"
                };
                match signals {
                    [i] => format!("{what} {}", self.text(sym, *i)),
                    [first, .., last] if panel.shared => {
                        format!("{what}s {sym}{first}..{sym}{last} {shared}")
                    }
                    _ => format!("{what}s"),
                }
            }
            (Kind::Estimate, [i]) => format!("state {}: plant and estimate", self.text(sym, *i)),
            (Kind::State, [i]) => format!("state {} (constrained)", self.text(sym, *i)),
            (Kind::State, signals) => {
                format!("constrained states {} {shared}", names(sym, signals))
            }
            (Kind::Estimate, signals) => {
                format!("states {} and estimates {shared}", names(sym, signals))
            }
            (Kind::Disturbance, _) => {
                let model = match self.problem.estimator.as_ref().map(|e| e.model) {
                    Some(DisturbanceModel::Output) => "output model: d adds to y",
                    Some(DisturbanceModel::Input) => "input model: d adds to u",
                    _ => "the spec's Bd, Cd",
                };
                format!("disturbance estimate ({model})")
            }
            (Kind::Measured, [i]) => format!("measured disturbance v{i} (fed forward)"),
            (Kind::Measured, signals) => {
                format!(
                    "measured disturbances {} (fed forward)",
                    names(sym, signals)
                )
            }
        }
    }

    /// The label of the panel's y axis: the signal with its name and unit, or the
    /// group's symbol with the unit its signals share.
    fn y_desc(&self, panel: &Panel) -> String {
        let sym = panel.kind.symbol();
        let labels = &self.problem.labels;
        match (panel.kind, panel.signals.as_slice()) {
            (Kind::Disturbance | Kind::Measured, [_, _, ..]) => String::from(sym),
            (_, [i]) => self.text(sym, *i),
            (_, [first, rest @ ..]) => match labels.unit(sym, *first) {
                Some(u) if rest.iter().all(|&i| labels.unit(sym, i) == Some(u)) => {
                    format!("{sym} [{u}]")
                }
                _ => String::from(sym),
            },
            _ => String::from(sym),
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
                self.companion(panel.kind, i, k).map(&mut take);
            }
            self.bounds(panel.kind, i).into_iter().for_each(&mut take);
            self.steady_range(panel.kind, i)
                .into_iter()
                .for_each(&mut take);
        }
        padded(lo, hi)
    }

    /// One panel: axes and grid, bounds, the panel's signals, status marks when
    /// `marks`, and the legend right of the plotting area.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        panel: &Panel,
        bottom: bool,
        marks: bool,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (y_lo, y_hi) = self.y_range(panel);
        let mut chart = self.draw_axes(area, panel, bottom, (y_lo, y_hi))?;
        let mut legend = Vec::new();
        // The signals first, the bounds over them: a bound that coincides with a
        // reference (or an output resting on it) stays visible.
        let steady = self.draw_steady(&mut chart, panel)?;
        self.draw_signals(&mut chart, panel, &mut legend)?;
        let bounds = self.draw_bounds(&mut chart, panel)?;
        legend.extend(bounds);
        legend.extend(steady);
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

    /// The panel's chart: caption, fault bands, grid, ticks and axis labels (the
    /// time axis label on the `bottom` panel only).
    fn draw_axes<'b, DB: DrawingBackend>(
        &self,
        area: &'b DrawingArea<DB, Shift>,
        panel: &Panel,
        bottom: bool,
        (y_lo, y_hi): (f64, f64),
    ) -> Result<Chart<'b, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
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

        let x_desc = if self.dt.is_some() {
            "time [s]"
        } else {
            "step k"
        };
        self.draw_fault_bands(&mut chart, y_lo, y_hi)?;
        let span = y_hi - y_lo;
        let y_fmt = move |v: &f64| tick(snap_zero(*v, span));
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(self.y_desc(panel))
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
        Ok(chart)
    }

    /// The panel's signals, each in its palette colour, with their legend entries.
    fn draw_signals<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        panel: &Panel,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let single = panel.signals.len() == 1;
        for (n, &i) in panel.signals.iter().enumerate() {
            let color = PALETTE[(n + panel.kind.color_offset()) % PALETTE.len()];
            match panel.kind {
                Kind::Output => self.draw_output(chart, i, color, single, legend)?,
                Kind::Estimate => self.draw_estimate(chart, i, color, legend)?,
                Kind::State => self.draw_state(chart, i, color, legend)?,
                Kind::Disturbance => self.draw_disturbance(chart, i, color, single, legend)?,
                Kind::Measured => self.draw_measured(chart, i, color, legend)?,
                Kind::Input => self.draw_input(chart, i, color, legend)?,
            }
        }
        Ok(())
    }

    /// Output y_i (solid, with dots while they are few) over its dashed reference.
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
            self.line(|k| self.companion(Kind::Output, i, k))
        } else {
            self.staircase(|k| self.companion(Kind::Output, i, k))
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
        legend.push(Entry::Line(format!("{} (output)", self.tag("y", i)), style));
        legend.push(Entry::Dashed(format!("r{i} (reference)"), ref_style));
        Ok(())
    }

    /// The plant's state x_i as a wide pale band, the estimate x̂_i dashed over it
    /// in the same colour: where they agree the dashes run inside the band.
    fn draw_estimate<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let plant = color.mix(0.35).stroke_width(6);
        let plant_line = self.line(|k| self.value(Kind::Estimate, i, k));
        chart.draw_series(plant_line.into_iter().map(|s| PathElement::new(s, plant)))?;
        let estimate = color.stroke_width(2);
        let estimate_line = self.line(|k| self.companion(Kind::Estimate, i, k));
        chart.draw_series(
            estimate_line
                .into_iter()
                .map(|s| DashedPathElement::new(s, 8, 5, estimate)),
        )?;
        legend.push(Entry::Line(format!("{} (plant)", self.tag("x", i)), plant));
        legend.push(Entry::Dashed(format!("xhat{i} (estimate)"), estimate));
        Ok(())
    }

    /// The disturbance estimate d̂_i (solid), over the step the plant was given
    /// (dashed) when the disturbance model describes it exactly.
    fn draw_disturbance<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        single: bool,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let injected = self.injected().map(|(sym, _)| {
            let style = if single { REF_COLOR } else { color }.stroke_width(2);
            (format!("{sym}{i} (injected)"), style)
        });
        if let Some((_, style)) = &injected {
            let step = self.staircase(|k| self.companion(Kind::Disturbance, i, k));
            chart.draw_series(
                step.into_iter()
                    .map(|s| DashedPathElement::new(s, 8, 5, *style)),
            )?;
        }
        let style = color.stroke_width(2);
        let segments = self.line(|k| self.value(Kind::Disturbance, i, k));
        chart.draw_series(segments.into_iter().map(|s| PathElement::new(s, style)))?;
        let on = match self.problem.estimator.as_ref().map(|e| e.model) {
            Some(DisturbanceModel::Output) => format!(" (on y{i})"),
            Some(DisturbanceModel::Input) => format!(" (on u{i})"),
            _ => String::new(),
        };
        legend.push(Entry::Line(format!("dhat{i}{on}"), style));
        if let Some((label, style)) = injected {
            legend.push(Entry::Dashed(label, style));
        }
        Ok(())
    }

    /// The measured disturbance v_i, held over each step as the plant sees it.
    fn draw_measured<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let style = color.stroke_width(2);
        let segments = self.staircase(|k| self.value(Kind::Measured, i, k));
        chart.draw_series(segments.into_iter().map(|s| PathElement::new(s, style)))?;
        legend.push(Entry::Line(format!("v{i} (measured)"), style));
        Ok(())
    }

    /// Input u_i as the zero-order hold it is.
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
        legend.push(Entry::Line(format!("{} (held)", self.tag("u", i)), style));
        // Where a move bound binds, the step's riser from u(k-1) to u(k) is drawn over
        // the staircase in the bounds' colour.
        let risers = self.binding_moves(i);
        if !risers.is_empty() {
            let limit = BOUND_COLOR.stroke_width(3);
            chart.draw_series(
                risers
                    .into_iter()
                    .map(|(x, a, b)| PathElement::new(vec![(x, a), (x, b)], limit)),
            )?;
            legend.push(Entry::Line(
                format!("{} move at limit", self.tag("u", i)),
                limit,
            ));
        }
        Ok(())
    }

    /// The steps at which input `i`'s move u(k) - u(k-1) lies on a finite bound of
    /// `constraints.du` (within 1e-6 relative): (x_k, u(k-1), u(k)), clamped, for the
    /// moves that are not zero. u(-1) is `simulation.u_prev`.
    fn binding_moves(&self, i: usize) -> Vec<(f64, f64, f64)> {
        let Some(du) = self.problem.constraints.du.as_ref() else {
            return Vec::new();
        };
        let (Some(&lo), Some(&hi)) = (du.min.get(i), du.max.get(i)) else {
            return Vec::new();
        };
        let on = |delta: f64, b: f64| b.is_finite() && (delta - b).abs() <= 1e-6 * b.abs().max(1.0);
        let mut prev = self.problem.simulation.u_prev.get(i).copied();
        let mut out = Vec::new();
        for (k, row) in self.trace.rows.iter().enumerate() {
            let cur = row.u.get(i).copied();
            if let (Some(a), Some(b)) = (prev, cur)
                && a.is_finite()
                && b.is_finite()
                && b != a
                && (on(b - a, hi) || on(b - a, lo))
            {
                out.push((self.xs[k], clamp(a), clamp(b)));
            }
            prev = cur;
        }
        out
    }

    /// A constrained state x_i of the plant (solid), under its bounds.
    fn draw_state<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        i: usize,
        color: RGBColor,
        legend: &mut Vec<Entry>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let style = color.stroke_width(2);
        let segments = self.line(|k| self.value(Kind::State, i, k));
        chart.draw_series(segments.into_iter().map(|s| PathElement::new(s, style)))?;
        legend.push(Entry::Line(format!("{} (plant)", self.tag("x", i)), style));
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
        let sym = panel.kind.symbol();
        let label = match panel.signals.as_slice() {
            [i] => format!("{} bounds", self.tag(sym, *i)),
            _ => format!("{sym} bounds"),
        };
        Ok(Some(Entry::Line(label, style)))
    }

    /// The finite ends of output `i`'s admissible steady range (output panels only).
    fn steady_range(&self, kind: Kind, i: usize) -> Vec<f64> {
        match (kind, self.steady.get(i)) {
            (Kind::Output, Some(&(lo, hi))) => [lo, hi]
                .into_iter()
                .filter(|v| v.is_finite())
                .map(clamp)
                .collect(),
            _ => Vec::new(),
        }
    }

    /// Dotted horizontal lines at the ends of the admissible steady output ranges
    /// of the panel's outputs; the legend entry when there were any.
    fn draw_steady<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        panel: &Panel,
    ) -> Result<Option<Entry>, DrawingAreaErrorKind<DB::ErrorType>> {
        let ends: Vec<f64> = panel
            .signals
            .iter()
            .flat_map(|&i| self.steady_range(panel.kind, i))
            .collect();
        if ends.is_empty() {
            return Ok(None);
        }
        let (x_lo, x_hi) = self.x_range;
        let style = STEADY_COLOR.stroke_width(1);
        chart.draw_series(
            ends.into_iter()
                .map(|v| DashedPathElement::new(vec![(x_lo, v), (x_hi, v)], 3, 3, style)),
        )?;
        Ok(Some(Entry::Dashed(
            String::from("admissible steady y"),
            style,
        )))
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
            crate::spec::error::shorten(label, LEGEND_CHARS),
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

/// The panels for `contents`, top to bottom: outputs, the states the outputs read
/// with their estimates, the other constrained states, the disturbance estimate, the
/// measured disturbances, inputs.
///
/// At most [`MAX_PANELS`]: d̂ and v take one panel each (all their components), every
/// other group with signals at least one; the rest goes to outputs, constrained states
/// and inputs in turn (in that order), then to the state estimates. A group with more signals than
/// panels carries the rest on its last panel. Without REFERENCE §5 signals this is one
/// panel per output and input while they fit, else at least half the panels for the
/// inputs they need and the rest for the outputs.
fn layout(contents: &Contents) -> Vec<Panel> {
    let singles = usize::from(contents.disturbances > 0) + usize::from(contents.measured > 0);
    let wants = [
        contents.outputs,
        contents.estimated.len(),
        contents.inputs,
        contents.constrained.len(),
    ];
    let mut got = wants.map(|w| w.min(1));
    let mut left = MAX_PANELS.saturating_sub(singles + got.iter().sum::<usize>());
    while left > 0 {
        let before = left;
        for g in [0, 3, 2] {
            if left > 0 && got[g] < wants[g] {
                got[g] += 1;
                left -= 1;
            }
        }
        if left == before {
            break;
        }
    }
    got[1] += (wants[1] - got[1]).min(left);

    let outputs: Vec<usize> = (0..contents.outputs).collect();
    let inputs: Vec<usize> = (0..contents.inputs).collect();
    let mut panels = group(Kind::Output, &outputs, got[0]);
    panels.extend(group(Kind::Estimate, &contents.estimated, got[1]));
    panels.extend(group(Kind::State, &contents.constrained, got[3]));
    for (kind, n) in [
        (Kind::Disturbance, contents.disturbances),
        (Kind::Measured, contents.measured),
    ] {
        if n > 0 {
            panels.push(Panel {
                kind,
                signals: (0..n).collect(),
                shared: false,
            });
        }
    }
    panels.extend(group(Kind::Input, &inputs, got[2]));
    panels
}

/// `panels` panels of `kind` for the signals `ids` (panels <= ids.len()): one signal
/// each, the last carrying the rest when there are more signals than panels.
fn group(kind: Kind, ids: &[usize], panels: usize) -> Vec<Panel> {
    (0..panels)
        .map(|p| {
            let shared = p + 1 == panels && ids.len() > panels;
            let signals = if shared {
                ids[p..].to_vec()
            } else {
                ids[p..=p].to_vec()
            };
            Panel {
                kind,
                signals,
                shared,
            }
        })
        .collect()
}

/// Signal names for a title: `x0..x3` for a run of indices, else `x0, x2, x5`.
fn names(sym: &str, ids: &[usize]) -> String {
    match ids {
        [] => String::new(),
        [i] => format!("{sym}{i}"),
        [first, .., last] if *last == first + ids.len() - 1 => {
            format!("{sym}{first}..{sym}{last}")
        }
        _ => {
            let all: Vec<String> = ids.iter().map(|i| format!("{sym}{i}")).collect();
            all.join(", ")
        }
    }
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
        Bounds, Codegen, Constraints, Estimator, Measured, Scalar, Simulation, Soft, Terminal,
        Trajectory,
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
                footprint: Default::default(),
                iteration_bound: Default::default(),
            },
            data_files: Vec::new(),
            labels: Default::default(),
            certify: Default::default(),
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

    /// Issue 17, item 7: names and units label titles, axes and legends; a panel for
    /// every constrained state; binding move limits drawn; bounds over the reference;
    /// the title says when the plant is not the model.
    #[test]
    fn figures_explain_themselves() {
        use crate::problem::{Label, Labels};
        let dir = temp_dir("explain");
        let mut p = problem(Some(0.1));
        let svg_of = |p: &Problem, t: &Trace, name: &str| {
            String::from_utf8(plot_ok(p, t, &dir.join(name))).unwrap()
        };
        let t = trace(&p, 50);
        // The plant of `problem` is the model: no mention.
        let plain = svg_of(&p, &t, "plain.svg");
        assert!(!plain.contains("plant differs"), "plain title");
        // Bounds are drawn over the reference: the first bound-coloured stroke comes
        // after the first reference-coloured one in the output panel.
        let (bound, reference) = ("#C81E1E", "#282828");
        let first = |s: &str, c: &str| s.find(c).unwrap_or(usize::MAX);
        assert!(
            first(&plain, reference) < first(&plain, bound),
            "the bounds are drawn under the reference"
        );
        p.labels = Labels {
            x: vec![Label {
                name: "speed".into(),
                unit: "m/s".into(),
            }],
            u: vec![Label {
                name: "throttle".into(),
                unit: String::new(),
            }],
            y: vec![Label {
                name: "speed".into(),
                unit: "m/s".into(),
            }],
        };
        p.simulation.plant_a = DMatrix::from_element(1, 1, 0.8);
        p.constraints.x = Some(Bounds {
            min: DVector::from_element(1, -0.5),
            max: DVector::from_element(1, f64::INFINITY),
        });
        p.constraints.du = Some(Bounds {
            min: DVector::from_element(1, -0.05),
            max: DVector::from_element(1, 0.05),
        });
        // A trace whose input ramps at the move limit for a few steps.
        let mut t = trace(&p, 50);
        p.simulation.u_prev = DVector::from_element(1, 0.0);
        for (k, row) in t.rows.iter_mut().enumerate().take(6) {
            row.u[0] = 0.05 * (k as f64 + 1.0);
        }
        let c = Contents::of(&p, &t);
        assert_eq!(c.constrained, [0]);
        assert_eq!(
            layout(&c).iter().map(|p| p.kind).collect::<Vec<_>>(),
            [Kind::Output, Kind::State, Kind::Input]
        );
        let f = Figure::new(&p, &t);
        assert_eq!(f.binding_moves(0).len(), 6);
        let svg = svg_of(&p, &t, "labelled.svg");
        for text in [
            "closed loop, the plant differs from the model",
            "output y0 speed [m/s]",
            "y0 speed [m/s]",
            "speed (output)",
            "state x0 speed [m/s] (constrained)",
            "input u0 throttle",
            "throttle (held)",
            "throttle move at limit",
            "throttle bounds",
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

    /// The contents of a problem without REFERENCE §5 signals.
    fn plain(outputs: usize, inputs: usize) -> Contents {
        Contents {
            outputs,
            inputs,
            ..Contents::default()
        }
    }

    #[test]
    fn many_signals_share_the_last_panels() {
        assert_eq!(layout(&plain(1, 1)).len(), 2);
        let l = layout(&plain(12, 3));
        assert_eq!(l.len(), MAX_PANELS);
        assert_eq!(l.iter().filter(|p| p.kind == Kind::Input).count(), 3);
        let out: usize = l
            .iter()
            .filter(|p| p.kind == Kind::Output)
            .map(|p| p.signals.len())
            .sum();
        assert_eq!(out, 12);
        let l = layout(&plain(10, 10));
        assert_eq!(l.len(), MAX_PANELS);
        assert_eq!(l.iter().map(|p| p.signals.len()).sum::<usize>(), 20);
        assert!(l[3].shared && l[7].shared);
        assert_eq!(layout(&plain(0, 3)).len(), 3);

        let (p, t) = many();
        let dir = temp_dir("many");
        let svg = plot_ok(&p, &t, &dir.join("many.svg"));
        assert!(String::from_utf8(svg).unwrap().contains("shared axes"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// The layout before REFERENCE §5 (outputs and inputs only), kept to pin the panel
    /// list of a spec without §5 keys.
    fn layout_before_section5(ny: usize, nu: usize) -> Vec<Panel> {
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

    #[test]
    fn layout_without_section5_is_unchanged() {
        for ny in 0..=20 {
            for nu in 0..=20 {
                assert_eq!(
                    layout(&plain(ny, nu)),
                    layout_before_section5(ny, nu),
                    "ny = {ny}, nu = {nu}"
                );
            }
        }
        // A problem and trace without REFERENCE §5 data give exactly those contents.
        let p = problem(Some(0.1));
        assert_eq!(Contents::of(&p, &trace(&p, 5)), plain(1, 1));
    }

    /// 64-bit FNV-1a, to pin figures without storing them.
    fn fnv(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// The SVGs of specs without REFERENCE §5 keys are byte for byte the figures drawn
    /// before §5 was added to the plot (hashes taken from that version). A deliberate
    /// change of the figure updates these numbers (last: issue 17, item 7, bounds drawn
    /// over the signals and a wider legend).
    #[test]
    fn figures_without_section5_are_byte_identical() {
        let dir = temp_dir("pinned");
        let p = problem(Some(0.1));
        let a = plot_ok(&p, &trace(&p, 50), &dir.join("a.svg"));
        let q = problem(None);
        let b = plot_ok(&q, &trace(&q, 40), &dir.join("b.svg"));
        let (m, t) = many();
        let c = plot_ok(&m, &t, &dir.join("c.svg"));
        assert_eq!(
            [fnv(&a), fnv(&b), fnv(&c)],
            [
                0x00b5_ab0b_6905_e9b2,
                0x3a0f_1c81_8cef_81db,
                0x4beb_50e4_06a5_ac15
            ]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// `problem` with an estimator (`model`, with nd = 1 unless `None`) and, when
    /// `measured`, one measured disturbance; C reads the only state.
    fn section5(model: DisturbanceModel, measured: bool) -> Problem {
        let mut p = problem(Some(0.1));
        let nd = usize::from(model != DisturbanceModel::None);
        let (bd, cd) = match model {
            DisturbanceModel::Input => (p.b.clone(), DMatrix::zeros(1, nd)),
            _ => (DMatrix::zeros(1, nd), DMatrix::identity(1, nd)),
        };
        p.estimator = Some(Estimator {
            model,
            bd,
            cd,
            qn: DMatrix::identity(1 + nd, 1 + nd),
            rn: DMatrix::identity(1, 1),
            x0: DVector::zeros(1),
            pp: DMatrix::identity(1 + nd, 1 + nd),
            l: DMatrix::from_element(1 + nd, 1, 0.5),
        });
        if measured {
            p.measured = Some(Measured {
                bv: DMatrix::from_element(1, 1, 0.05),
                dv: DMatrix::zeros(1, 1),
            });
            p.simulation.measured = Some(Trajectory {
                points: vec![
                    DVector::from_element(1, 0.0),
                    DVector::from_element(1, -1.0),
                ],
                starts: vec![0, 20],
                interpolate: Interpolate::Step,
                preview: false,
            });
        }
        p
    }

    /// `trace` of `p` with an estimate that converges to the state and, with an
    /// estimator model, an input step of 0.3 from step 25 that d̂ picks up; v from
    /// `simulation.measured`.
    fn section5_trace(p: &Problem, steps: u64) -> Trace {
        let nd = p.nd();
        let mut t = trace(p, steps);
        for row in &mut t.rows {
            let k = row.k as f64;
            let mut e = DVector::zeros(1 + nd);
            e[0] = row.x[0] * (1.0 - 0.8_f64.powf(k));
            if nd > 0 && row.k >= 25 {
                e[1] = 0.3 * (1.0 - 0.7_f64.powf(k - 25.0));
            }
            row.estimate = Some(e);
            row.v = p.measured_at(row.k);
        }
        t
    }

    fn kinds(panels: &[Panel]) -> Vec<Kind> {
        panels.iter().map(|p| p.kind).collect()
    }

    #[test]
    fn panel_list_follows_the_section5_data() {
        use Kind::*;
        let p = section5(DisturbanceModel::Output, true);
        let t = section5_trace(&p, 40);
        let c = Contents::of(&p, &t);
        assert_eq!(
            c,
            Contents {
                constrained: Vec::new(),
                outputs: 1,
                estimated: vec![0],
                disturbances: 1,
                measured: 1,
                inputs: 1,
            }
        );
        assert_eq!(
            kinds(&layout(&c)),
            [Output, Estimate, Disturbance, Measured, Input]
        );
        // Estimator only, measured only, a plain state estimator (nd = 0).
        let p = section5(DisturbanceModel::Input, false);
        let l = layout(&Contents::of(&p, &section5_trace(&p, 40)));
        assert_eq!(kinds(&l), [Output, Estimate, Disturbance, Input]);
        let mut p = section5(DisturbanceModel::Input, true);
        p.estimator = None;
        let l = layout(&Contents::of(&p, &section5_trace(&p, 40)));
        assert_eq!(kinds(&l), [Output, Measured, Input]);
        let p = section5(DisturbanceModel::None, false);
        let l = layout(&Contents::of(&p, &section5_trace(&p, 40)));
        assert_eq!(kinds(&l), [Output, Estimate, Input]);
        // No estimate in the trace (an engine that reports none): no estimate panels.
        let p = section5(DisturbanceModel::Output, false);
        assert_eq!(
            kinds(&layout(&Contents::of(&p, &trace(&p, 40)))),
            [Output, Input]
        );
        // Only the states C reads are compared with their estimates.
        let mut p = section5(DisturbanceModel::Output, false);
        p.a = DMatrix::identity(4, 4);
        p.c = DMatrix::from_row_slice(1, 4, &[0.0, 2.0, 0.0, -1.0]);
        let mut t = trace(&problem(Some(0.1)), 5);
        for row in &mut t.rows {
            row.estimate = Some(DVector::zeros(5));
        }
        let c = Contents::of(&p, &t);
        assert_eq!(c.estimated, [1, 3]);
        let l = layout(&c);
        assert_eq!(kinds(&l), [Output, Estimate, Estimate, Disturbance, Input]);
        assert_eq!(
            (l[1].signals.clone(), l[2].signals.clone()),
            (vec![1], vec![3])
        );
    }

    #[test]
    fn section5_layout_stays_within_the_panel_budget() {
        use Kind::*;
        let big = Contents {
            constrained: Vec::new(),
            outputs: 6,
            estimated: vec![0, 2, 3, 5, 7, 8],
            disturbances: 6,
            measured: 3,
            inputs: 5,
        };
        let l = layout(&big);
        assert_eq!(l.len(), MAX_PANELS);
        let count = |k| l.iter().filter(|p| p.kind == k).count();
        let carried = |k| -> Vec<usize> {
            l.iter()
                .filter(|p| p.kind == k)
                .flat_map(|p| p.signals.clone())
                .collect()
        };
        assert_eq!(
            [
                count(Output),
                count(Estimate),
                count(Disturbance),
                count(Measured),
                count(Input)
            ],
            [3, 1, 1, 1, 2]
        );
        assert_eq!(carried(Output), (0..6).collect::<Vec<_>>());
        assert_eq!(carried(Estimate), big.estimated);
        assert_eq!(carried(Disturbance), (0..6).collect::<Vec<_>>());
        assert_eq!(carried(Input), (0..5).collect::<Vec<_>>());
        assert!(l[2].shared && l[3].shared && l[7].shared && !l[1].shared && !l[6].shared);
        // Outputs and inputs are served before the state estimates.
        let l = layout(&Contents {
            constrained: Vec::new(),
            outputs: 2,
            estimated: vec![0, 1, 2, 3, 4],
            disturbances: 2,
            measured: 0,
            inputs: 2,
        });
        assert_eq!(
            kinds(&l),
            [
                Output,
                Output,
                Estimate,
                Estimate,
                Estimate,
                Disturbance,
                Input,
                Input
            ]
        );
        assert!(l[4].shared && l[4].signals == [2, 3, 4]);
        assert_eq!(names("x", &[2, 3, 4]), "x2..x4");
        assert_eq!(names("x", &[0, 2, 5]), "x0, x2, x5");
    }

    #[test]
    fn svg_of_an_estimator_loop_has_the_new_panels() {
        let dir = temp_dir("section5");
        let mut p = section5(DisturbanceModel::Input, true);
        p.simulation.input_disturbance = Some(StepDisturbance {
            at: 25,
            value: DVector::from_element(1, 0.3),
        });
        let t = section5_trace(&p, 50);
        let svg = String::from_utf8(plot_ok(&p, &t, &dir.join("est.svg"))).unwrap();
        for text in [
            "output y0",
            "r0 (reference)",
            "state x0: plant and estimate",
            "x0 (plant)",
            "xhat0 (estimate)",
            "disturbance estimate (input model: d adds to u)",
            "dhat0 (on u0)",
            "w_u0 (injected)",
            "measured disturbance v0 (fed forward)",
            "v0 (measured)",
            "input u0",
            "u0 bounds",
            "unmeasured input disturbance 0.3 from t = 2.5 s",
        ] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
        // An output model without a matching step: no injected line.
        let p = section5(DisturbanceModel::Output, false);
        let svg = plot_ok(&p, &section5_trace(&p, 50), &dir.join("out.svg"));
        let svg = String::from_utf8(svg).unwrap();
        assert!(svg.contains("dhat0 (on y0)") && svg.contains("d adds to y"));
        assert!(!svg.contains("injected") && !svg.contains("measured"));
        plot_ok(&p, &section5_trace(&p, 50), &dir.join("out.png"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn broken_estimates_leave_gaps_not_panics() {
        let dir = temp_dir("section5-bad");
        let p = section5(DisturbanceModel::Output, true);
        let mut t = section5_trace(&p, 30);
        for (k, row) in t.rows.iter_mut().enumerate() {
            match k % 4 {
                0 => row.estimate = None,
                1 => row.estimate = Some(DVector::zeros(7)),
                2 => row.v = DVector::from_element(1, f64::NAN),
                _ => {
                    if let Some(e) = row.estimate.as_mut() {
                        e[1] = f64::INFINITY;
                    }
                }
            }
        }
        plot_ok(&p, &t, &dir.join("bad.svg"));
        plot_ok(&p, &t, &dir.join("bad.png"));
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
        let mut p = section5(DisturbanceModel::Input, true);
        p.simulation.input_disturbance = Some(StepDisturbance {
            at: 25,
            value: DVector::from_element(1, 0.3),
        });
        plot(&p, &section5_trace(&p, 50), &dir.join("section5.png")).unwrap();
    }

    #[test]
    fn grid_draws_every_cell_with_its_title_and_steady_range() {
        let dir = temp_dir("grid");
        let p = problem(Some(0.1));
        let a = trace(&p, 50);
        let mut b = trace(&p, 50);
        b.rows[10].status = -1;
        let cells = [
            GridCell {
                problem: &p,
                trace: &a,
                title: String::from("left cell"),
                steady_outputs: vec![(-0.75, 0.75)],
            },
            GridCell {
                problem: &p,
                trace: &b,
                title: String::from("right cell"),
                steady_outputs: Vec::new(),
            },
        ];
        let path = dir.join("grid.svg");
        plot_grid(&cells, 2, &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        for text in [
            "left cell",
            "right cell",
            "admissible steady y",
            "status &lt; 0 (error)",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }
        assert!(!svg.contains("speed_loop: closed loop"));
        // Two columns of CELL_WIDTH, one row as high as one figure.
        let one = Figure::new(&p, &a).height();
        assert!(
            svg.contains(&format!("width=\"{}\" height=\"{one}\"", 2 * CELL_WIDTH)),
            "{}",
            &svg[..200]
        );
        // The steady range is drawn once (one legend entry), only where it was given.
        assert_eq!(svg.matches("admissible steady y").count(), 1);
        let png = dir.join("grid.png");
        plot_grid(&cells, 1, &png).unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
        for (cells, cols) in [(&cells[..0], 2), (&cells[..], 0)] {
            assert!(matches!(
                plot_grid(cells, cols, &path),
                Err(PlotError {
                    cause: PlotCause::NothingToPlot,
                    ..
                })
            ));
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
