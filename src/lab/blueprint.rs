//! The default layout a recording opens with in the Rerun viewer (its blueprint, sent with
//! every recording): the 3D fault (grains, plates, the tracked trajectories and the mode's
//! arrows) beside the events log, and tabs of the measurements — the plate signals (x, μ_eff
//! and the pressure each in its own plot), the seismogram, the song and its spectrogram (an image: ω against time), the replica spectrum
//! Ĉ(ω), the knock's ring and spectrum, the resonance scan and the twin faults. Every view
//! names entities the recorder writes ([`VIEWS`]), so a test can hold the two together.
//!
//! May use: the Rerun SDK (the lab layer's recording crate).

use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial3DView, Tabs,
    TensorView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

/// The timeline of simulated time in thousandths of a time unit (a sequence: the viewer
/// shows it as the number it is, where `sim_time`, a duration of one second per time unit,
/// is labelled in seconds).
pub const MILLI_TIMELINE: &str = "t_milli";

/// What a view shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewKind {
    /// Points, arrows and strips in 3D.
    Space3d,
    /// Scalars against time.
    TimeSeries,
    /// The latest bar chart.
    BarChart,
    /// Text log.
    TextLog,
    /// An image of numbers (the spectrogram).
    Tensor,
}

/// Every view of the blueprint: its tab (or `""` beside the 3D view), its name, its kind and
/// the entity paths it shows (each written by the recorder; a path ending in `/**` is that
/// entity and its children).
pub const VIEWS: &[(&str, &str, ViewKind, &[&str])] = &[
    (
        "",
        "the fault",
        ViewKind::Space3d,
        &["/grains", "/plates/**", "/trajectories", "/mode/shape"],
    ),
    ("", "events", ViewKind::TextLog, &["/events"]),
    (
        "Fault",
        "top-plate x [d]",
        ViewKind::TimeSeries,
        &["/plate/x"],
    ),
    (
        "Fault",
        "μ_eff",
        ViewKind::TimeSeries,
        &["/friction/mu_eff"],
    ),
    (
        "Fault",
        "pressure p(t) [k_m/d]",
        ViewKind::TimeSeries,
        &["/perturbation/pressure"],
    ),
    (
        "Seismogram",
        "plates' normal forces [k_m d]",
        ViewKind::TimeSeries,
        &["/seismogram/normal_forces"],
    ),
    (
        "Seismogram",
        "song: share and amplitude near ω_ring",
        ViewKind::TimeSeries,
        &["/song/share", "/song/amplitude"],
    ),
    (
        "Seismogram",
        "spectrogram in blocks of 50 time units: ω up (to 4π rad/time), time across [dB re load²]",
        ViewKind::Tensor,
        &["/song/spectrogram"],
    ),
    (
        "Spectrum",
        "Ĉ(ω) of the latest replica against ω [π rad/time]",
        ViewKind::BarChart,
        &["/spectrum/c_hat"],
    ),
    (
        "Spectrum",
        "ω* and ω_AF [π rad/time]",
        ViewKind::TimeSeries,
        &["/spectrum/omega_star", "/spectrum/omega_af"],
    ),
    (
        "Knock",
        "the knock's ring and its fit (red) [load] against the time since it [time units]",
        ViewKind::BarChart,
        &["/knock/ring", "/knock/fit"],
    ),
    (
        "Knock",
        "the ring's spectrum [load²] against ω [π rad/time]",
        ViewKind::BarChart,
        &["/knock/spectrum"],
    ),
    (
        "Scan",
        "time to the next slip [time units] against ω [π rad/time]",
        ViewKind::BarChart,
        &["/scan/**"],
    ),
    (
        "Twin faults",
        "each copy's x and μ_eff",
        ViewKind::TimeSeries,
        &["/twins/**"],
    ),
];

/// The tabs, in their order.
const TABS: [&str; 6] = [
    "Fault",
    "Seismogram",
    "Spectrum",
    "Knock",
    "Scan",
    "Twin faults",
];

fn view(name: &str, kind: ViewKind, contents: &[&str]) -> ContainerLike {
    let queries: Vec<String> = contents.iter().map(|p| format!("+ {p}")).collect();
    match kind {
        ViewKind::Space3d => Spatial3DView::new(name)
            .with_origin("/")
            .with_contents(queries)
            .into(),
        ViewKind::TimeSeries => TimeSeriesView::new(name)
            .with_origin("/")
            .with_contents(queries)
            .into(),
        ViewKind::BarChart => BarChartView::new(name)
            .with_origin("/")
            .with_contents(queries)
            .into(),
        ViewKind::Tensor => TensorView::new(name)
            .with_origin("/")
            .with_contents(queries)
            .into(),
        ViewKind::TextLog => TextLogView::new(name)
            .with_origin("/")
            .with_contents(queries)
            .into(),
    }
}

/// The session's blueprint (see the module doc), on the `t_milli` timeline (simulated time in
/// thousandths of a time unit, labelled as the number it is).
pub fn session_blueprint() -> Blueprint {
    let beside: Vec<ContainerLike> = VIEWS
        .iter()
        .filter(|v| v.0.is_empty())
        .map(|&(_, name, kind, contents)| view(name, kind, contents))
        .collect();
    let tabs: Vec<ContainerLike> = TABS
        .iter()
        .map(|tab| {
            let views: Vec<ContainerLike> = VIEWS
                .iter()
                .filter(|v| v.0 == *tab)
                .map(|&(_, name, kind, contents)| view(name, kind, contents))
                .collect();
            Vertical::new(views).with_name(*tab).into()
        })
        .collect();
    let root = Horizontal::new([
        Vertical::new(beside).with_row_shares([3.0, 1.0]).into(),
        Tabs::new(tabs).into(),
    ])
    .with_column_shares([1.0, 1.0]);
    Blueprint::new(root).with_time_panel(TimePanel::new().with_timeline(MILLI_TIMELINE))
}

/// How a recording's blueprint is sent: active when the recording opens, and the viewer's
/// default for this application.
pub fn activation() -> BlueprintActivation {
    BlueprintActivation {
        make_active: true,
        make_default: true,
    }
}
