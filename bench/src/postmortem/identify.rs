//! Identification: the uncertain parameters of the plant (drag coefficient, structure
//! displacement, pitch damping, breakout suction factor) fitted to a log by weighted least
//! squares on the re-simulation ([`super::resim`]), each with its uncertainty.
//!
//! The residuals are the measured depth and pitch minus the re-simulated ones at the measured
//! samples, each signal weighted by its own noise (estimated from the log), samples inside an
//! anomaly of that sensor (stuck, disagreeing) left out. The minimiser is a Levenberg–Marquardt
//! on nalgebra (the `levenberg-marquardt` crate is built on an older nalgebra than the
//! workspace's, a second copy for one solver of forty lines): a damped Gauss–Newton step on
//! parameters scaled by their prior values, the Jacobian by central differences, columns
//! computed on two threads.
//!
//! The uncertainty is the covariance of the estimate from the readings' noise, carried both
//! ways a reading enters the fit: as a compared sample, and through the measured motion of the
//! anchor whose local fit it is in, which moves a whole segment of predictions, and the bias of
//! that local fit where the motion is not a quadratic over its window ([`spread`]).
//! Taking every sample for an independent one instead (`s² (JᵀJ)⁻¹`) would claim far more
//! certainty than the log holds. A parameter
//! whose standard uncertainty is more than [`OBSERVABLE`] of its value is not observable from
//! the log: it is put back to its prior value, the others are fitted again without it, and the
//! report gives its uncertainty instead of a number.

use nalgebra::{DMatrix, DVector};
use plant_sim::ScenarioFile;
use plant_sim::config::BreakoutMode;

use super::analysis::{self, Analysis};
use super::obs::{Observations, Signal};
use super::read;
use super::resim::{self, Anchor, Resim, Segmented};

/// A parameter whose standard uncertainty exceeds this fraction of its value is not observable.
pub const OBSERVABLE: f64 = 0.25;
/// A release time less certain than this is not observable, s.
pub const RELEASE_OBSERVABLE: f64 = 1.0;
/// The relative step of the differences (of each parameter's prior value). Small: the free
/// ascent after the release is unstable, so the residuals bend within a few hundred sigmas of
/// the displacement. A step of 1e-3 (6e-3 m3 of displacement, 100 to 300 sigmas) gave a secant,
/// not the slope: the minimiser stopped where the secants' gradient vanished, up to 6 sigmas
/// from the minimum, and the covariance from them understated the spread of the estimates
/// (measured on one trajectory with fresh noise: 2.2 to 4 times). At 1e-5 and 1e-6 the
/// estimates agree to every printed digit; the re-simulation is deterministic, so the rounding
/// of a difference this small is far below the noise.
pub const DIFF_STEP: f64 = 1e-5;
/// The two sides' differences agreeing within this fraction are averaged (a central
/// difference); else the smaller is taken.
pub const ONE_SIDED: f64 = 0.2;
/// The re-simulation runs alone from the log's start to this long after breakout, s: the
/// breakout transient, where drag and the suction factor show.
pub const FIRST_SEGMENT: f64 = 20.0;
/// After it, the re-simulation is started again from the measured motion this often, s. A
/// free vessel is unstable in depth (the bags' gas expands as it rises: at 30 m with 3 m3 of
/// gas, the lift falls by about 800 N per metre of depth, an error growing e-fold in 4 s), so a
/// longer segment would amplify the error of the measured starting motion past what the
/// parameters change.
pub const SEGMENT: f64 = 4.0;
/// Half-width of the local quadratic fit that gives the measured motion at an anchor, s: the
/// widest it takes (and what keeps an anchor clear of a stuck sensor's readings).
pub const ANCHOR_HALF_WINDOW: f64 = 1.5;
/// The half-widths an anchor's local fit chooses from ([`LocalFit::chosen`]), s.
pub const ANCHOR_HALF_WINDOWS: [f64; 4] = [0.5, 0.75, 1.0, ANCHOR_HALF_WINDOW];
/// A local fit's cubic difference beyond this many of its noise's standard deviations says
/// the motion is not a quadratic over the fit's window.
pub const SIGNIFICANT: f64 = 3.0;
/// Iterations of the minimiser at most.
pub const MAX_ITERATIONS: usize = 30;
/// The fit has converged when the cost falls by less than this fraction in a step.
pub const COST_TOLERANCE: f64 = 1e-6;
/// The identification compares the lift: the log up to this long after the depth first came
/// within the hold tolerance of the target, s (or the whole log when it never did). The hold
/// after it tells little more of the vessel than its first minutes, and every evaluation would
/// re-simulate all of it: an hour's log costs what its lift costs.
pub const AFTER_ARRIVAL: f64 = 120.0;
/// At most this many samples of each signal are compared (evenly spread), to bound the work.
pub const MAX_SAMPLES: usize = 6000;

/// A parameter of the identification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// `vessel.drag_coefficient`.
    DragCoefficient,
    /// `vessel.displacement`, m3.
    Displacement,
    /// `vessel.pitch_damping`, N m s.
    PitchDamping,
    /// When the seabed let the vessel go, s on the log's clock (fitted: the re-simulation
    /// releases the vessel then, by breakout mode `time`).
    ReleaseTime,
    /// `scenario.k_p`, the breakout suction factor: not fitted but derived, the lift over the
    /// submerged weight at the fitted release, less one (force breakout only).
    SuctionFactor,
}

impl Param {
    /// The fitted parameters.
    pub const FITTED: [Param; 4] = [
        Param::DragCoefficient,
        Param::Displacement,
        Param::PitchDamping,
        Param::ReleaseTime,
    ];

    /// Its name: the scenario key, or what it is.
    pub fn key(self) -> &'static str {
        match self {
            Param::DragCoefficient => "vessel.drag_coefficient",
            Param::Displacement => "vessel.displacement",
            Param::PitchDamping => "vessel.pitch_damping",
            Param::ReleaseTime => "release time",
            Param::SuctionFactor => "scenario.k_p",
        }
    }

    /// In words, with the unit.
    pub fn describe(self) -> &'static str {
        match self {
            Param::DragCoefficient => "drag coefficient",
            Param::Displacement => "structure displacement (m3)",
            Param::PitchDamping => "pitch damping (N m s)",
            Param::ReleaseTime => "release from the seabed (s)",
            Param::SuctionFactor => "breakout suction factor (derived)",
        }
    }

    /// Its value in the identification's scenario `f` (the release time is its breakout time,
    /// the breakout mode `time`).
    pub fn get(self, f: &ScenarioFile) -> f64 {
        match self {
            Param::DragCoefficient => f.vessel.drag_coefficient,
            Param::Displacement => f.vessel.displacement,
            Param::PitchDamping => f.vessel.pitch_damping,
            Param::ReleaseTime => f.scenario.breakout_time,
            Param::SuctionFactor => f.scenario.k_p,
        }
    }

    /// Sets it in `f`, kept inside the physical range.
    pub fn set(self, f: &mut ScenarioFile, v: f64) {
        let (lo, hi) = self.range();
        let v = v.clamp(lo, hi);
        match self {
            Param::DragCoefficient => f.vessel.drag_coefficient = v,
            Param::Displacement => f.vessel.displacement = v,
            Param::PitchDamping => f.vessel.pitch_damping = v,
            Param::ReleaseTime => f.scenario.breakout_time = v,
            Param::SuctionFactor => f.scenario.k_p = v,
        }
    }

    /// The physical range the fit stays in.
    fn range(self) -> (f64, f64) {
        match self {
            Param::DragCoefficient => (0.01, 20.0),
            Param::Displacement => (1e-3, 1e3),
            // A damping: the moment opposes the pitch rate (negative by the model's sign).
            Param::PitchDamping => (-1e7, -1e-3),
            Param::ReleaseTime => (0.0, 1e7),
            Param::SuctionFactor => (0.0, 10.0),
        }
    }

    /// The unit its fit is scaled by: its prior magnitude; 1 s for the release time.
    fn scale(self, prior: &ScenarioFile) -> f64 {
        if self == Param::ReleaseTime {
            return 1.0;
        }
        let v = self.get(prior).abs();
        if v > 0.0 { v } else { 1.0 }
    }

    /// Whether an estimate of standard uncertainty `sigma` says something: under
    /// [`OBSERVABLE`] of its value; for the release time, under [`RELEASE_OBSERVABLE`].
    fn determined(self, value: f64, sigma: f64) -> bool {
        match self {
            Param::ReleaseTime => sigma <= RELEASE_OBSERVABLE,
            _ => sigma <= OBSERVABLE * value.abs(),
        }
    }
}

/// One parameter's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// Which.
    pub param: Param,
    /// The value it started from (the scenario's).
    pub prior: f64,
    /// The fitted value (the prior when not observable).
    pub value: f64,
    /// Its standard uncertainty (infinite when the log does not constrain it at all).
    pub sigma: f64,
    /// Whether the log determines it (uncertainty under [`OBSERVABLE`] of its value).
    pub observable: bool,
}

/// The residual of one signal, before and after the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalFit {
    /// Which signal (`depth (m)`, `pitch (deg)`).
    pub name: String,
    /// Samples compared.
    pub samples: usize,
    /// Samples left out (inside the sensor's anomalies).
    pub excluded: usize,
    /// The noise the weights used (estimated from the log's successive differences).
    pub noise: f64,
    /// RMS of measured minus predicted, with the prior parameters.
    pub rms_before: f64,
    /// The same with the fitted ones.
    pub rms_after: f64,
}

/// An identification.
#[derive(Debug, Clone)]
pub struct Identification {
    /// Each parameter.
    pub params: Vec<Fitted>,
    /// Each signal's fit.
    pub signals: Vec<SignalFit>,
    /// Pairs of fitted parameters whose estimates are strongly correlated (|r| > 0.9).
    pub correlated: Vec<(Param, Param, f64)>,
    /// Segments the re-simulation ran in (restarted from the measured motion between them).
    pub segments: usize,
    /// Iterations of the minimiser.
    pub iterations: usize,
    /// Re-simulations run.
    pub evaluations: usize,
    /// The anchors whose measured motion's error the uncertainty carries.
    pub anchors: usize,
    /// How many of them were fitted over less than the widest window, the motion being no
    /// quadratic over it ([`ANCHOR_HALF_WINDOWS`]).
    pub narrowed: usize,
    /// The part of the log compared (the lift: to [`AFTER_ARRIVAL`] after the depth reached
    /// the target), s.
    pub compared: (f64, f64),
    /// The field case with the fitted values, for `bench sim`.
    pub scenario: ScenarioFile,
    /// The re-simulation with the fitted values.
    pub resim: Resim,
}

/// The measured samples one signal is compared at.
struct Compared {
    name: &'static str,
    /// Which measured signal the samples are of.
    source: Measured,
    t: Vec<f64>,
    y: Vec<f64>,
    /// Each sample's index in the measured signal.
    index: Vec<usize>,
    noise: f64,
    excluded: usize,
    /// How long the sensor's reading takes from sampling to the log, s: each reading is
    /// compared with the prediction that long before it.
    latency: f64,
    predicted: fn(&Resim) -> &Signal,
}

/// The noise of a signal: the median absolute successive difference over √2, scaled to a
/// standard deviation (0.6745), floored at its smallest step so a quantised signal is not
/// taken for a perfect one.
fn noise_of(y: &[f64]) -> f64 {
    let mut d: Vec<f64> = y.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    if d.is_empty() {
        return 1.0;
    }
    let step = d
        .iter()
        .copied()
        .filter(|x| *x > 0.0)
        .fold(f64::INFINITY, f64::min);
    d.sort_by(f64::total_cmp);
    let mad = d[d.len() / 2];
    let sigma = mad / 0.6745 / std::f64::consts::SQRT_2;
    sigma.max(if step.is_finite() { step } else { 1e-6 })
}

/// The measured signals the fit compares, and which the anchors' motion is fitted to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Measured {
    Depth = 0,
    Pitch = 1,
}

impl Measured {
    fn of(self, obs: &Observations) -> &Signal {
        match self {
            Measured::Depth => &obs.depth,
            Measured::Pitch => &obs.pitch_deg,
        }
    }

    /// Its readings' noise: the one the compared samples are weighted by, else the whole
    /// signal's.
    fn noise(self, signals: &[Compared], obs: &Observations) -> f64 {
        signals
            .iter()
            .find(|s| s.source == self)
            .map_or_else(|| noise_of(&self.of(obs).y), |s| s.noise)
    }
}

fn compared(
    name: &'static str,
    source: Measured,
    obs: &Observations,
    span: (f64, f64),
    exclude: &[(f64, f64)],
    latency: f64,
    predicted: fn(&Resim) -> &Signal,
) -> Option<Compared> {
    let s = source.of(obs);
    let (mut t, mut y, mut index, mut excluded) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for (j, (&ti, &yi)) in s.t.iter().zip(&s.y).enumerate() {
        if ti < span.0 || ti > span.1 || !yi.is_finite() {
            continue;
        }
        if exclude.iter().any(|(a, b)| ti >= *a && ti <= *b) {
            excluded += 1;
            continue;
        }
        t.push(ti);
        y.push(yi);
        index.push(j);
    }
    if t.len() < 10 {
        return None;
    }
    let every = t.len().div_ceil(MAX_SAMPLES);
    let noise = noise_of(&y);
    let t: Vec<f64> = t.into_iter().step_by(every).collect();
    let y: Vec<f64> = y.into_iter().step_by(every).collect();
    let index: Vec<usize> = index.into_iter().step_by(every).collect();
    Some(Compared {
        name,
        source,
        t,
        y,
        index,
        noise,
        excluded,
        latency,
        predicted,
    })
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

/// The problem: the log, the signals compared, how to re-simulate, what is free.
struct Problem<'a> {
    obs: &'a Observations,
    /// The prior: every parameter not free takes its value from here.
    base: ScenarioFile,
    rest: Option<f64>,
    ascent: &'a Signal,
    signals: Vec<Compared>,
    /// Where the re-simulation starts again from the measured motion.
    anchors: Vec<Anchor>,
    /// The readings each anchor's motion was fitted to.
    anchor_fits: Vec<AnchorFit>,
    /// The free parameters and their scales (the prior's magnitudes).
    params: Vec<Param>,
    scale: Vec<f64>,
    /// The samples compared lie in this window, s.
    window: (f64, f64),
}

impl Problem<'_> {
    /// The scenario at scaled parameters `x`.
    fn file(&self, x: &[f64]) -> ScenarioFile {
        let mut f = self.base.clone();
        for ((p, s), v) in self.params.iter().zip(&self.scale).zip(x) {
            p.set(&mut f, v * s);
        }
        f
    }

    /// The free parameters of `f`, scaled.
    fn x_of(&self, f: &ScenarioFile) -> Vec<f64> {
        self.params
            .iter()
            .zip(&self.scale)
            .map(|(p, s)| p.get(f) / s)
            .collect()
    }

    /// The samples of `s` inside the window.
    fn inside(&self, s: &Compared) -> std::ops::Range<usize> {
        s.t.partition_point(|t| *t < self.window.0)..s.t.partition_point(|t| *t <= self.window.1)
    }

    /// The weighted residuals (measured minus predicted, over the noise) at `x`, every signal
    /// after the other, and the re-simulation.
    fn eval(&self, x: &[f64]) -> Option<(DVector<f64>, Resim)> {
        self.eval_from(x, &self.anchors)
    }

    /// [`Problem::eval`] with the segments started from `anchors` instead.
    fn eval_from(&self, x: &[f64], anchors: &[Anchor]) -> Option<(DVector<f64>, Resim)> {
        let seg = Segmented {
            until: self.window.1,
            anchors,
        };
        let r = resim::resimulate_until(self.obs, &self.file(x), self.rest, self.ascent, seg)?;
        let n: usize = self.signals.iter().map(|s| self.inside(s).len()).sum();
        let mut out = DVector::zeros(n);
        let mut i = 0;
        for s in &self.signals {
            let p = (s.predicted)(&r);
            let k = self.inside(s);
            for (&t, &y) in s.t[k.clone()].iter().zip(&s.y[k]) {
                // A prediction that fails (no value) counts as far off, not as agreement.
                out[i] = p.at(t - s.latency).map_or(1e3, |v| y - v) / s.noise;
                i += 1;
            }
        }
        Some((out, r))
    }

    /// The Jacobian of the residuals at `x` (where they are `r`) by differences, a thread per
    /// column. Central where the two sides agree; where they do not, the side that changes
    /// less: the residuals have a cliff beside the breakout (a vessel a little heavier, or held
    /// a little harder, is not released by the recorded inflation at all), and a difference
    /// across it says nothing of the slope on the side the fit is on.
    fn jacobian(&self, x: &[f64], r: &DVector<f64>) -> Option<DMatrix<f64>> {
        let cols: Vec<Option<DVector<f64>>> = std::thread::scope(|sc| {
            let handles: Vec<_> = (0..x.len())
                .map(|j| {
                    sc.spawn(move || {
                        let (mut up, mut down) = (x.to_vec(), x.to_vec());
                        up[j] += DIFF_STEP;
                        down[j] -= DIFF_STEP;
                        let (ru, _) = self.eval(&up)?;
                        let (rd, _) = self.eval(&down)?;
                        let (fwd, back) = ((ru - r) / DIFF_STEP, (r - rd) / DIFF_STEP);
                        let (nf, nb) = (fwd.norm(), back.norm());
                        Some(if (&fwd - &back).norm() <= ONE_SIDED * nf.max(nb) {
                            (fwd + back) / 2.0
                        } else if nf < nb {
                            fwd
                        } else {
                            back
                        })
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a Jacobian column's thread"))
                .collect()
        });
        let mut jac = DMatrix::zeros(r.len(), x.len());
        for (j, c) in cols.into_iter().enumerate() {
            jac.set_column(j, &c?);
        }
        Some(jac)
    }

    /// Makes `free` the fitted parameters, on the samples of `window`.
    fn free(&mut self, free: &[Param], window: (f64, f64)) {
        self.params = free.to_vec();
        self.scale = free.iter().map(|p| p.scale(&self.base)).collect();
        self.window = window;
    }
}

/// A minimum.
struct Minimum {
    x: Vec<f64>,
    r: DVector<f64>,
    resim: Resim,
    jac: DMatrix<f64>,
    iterations: usize,
    evaluations: usize,
}

/// Levenberg–Marquardt from `x0` (scaled parameters), with Marquardt's diagonal scaling.
fn minimise(p: &Problem, x0: Vec<f64>) -> Option<Minimum> {
    let (mut r, mut resim) = p.eval(&x0)?;
    let mut x = x0;
    let mut evaluations = 1 + 2 * x.len();
    let mut jac = p.jacobian(&x, &r)?;
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    'outer: while iterations < MAX_ITERATIONS && !x.is_empty() {
        iterations += 1;
        let jtj = jac.transpose() * &jac;
        let g = jac.transpose() * &r;
        // Raise the damping until a step lowers the cost; none at any damping: a minimum.
        loop {
            if lambda > 1e10 {
                break 'outer;
            }
            let mut a = jtj.clone();
            for i in 0..x.len() {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            // J is the Jacobian of the residuals: the Gauss–Newton step is -(JᵀJ)⁻¹ Jᵀ r. The
            // trial is read back through the scenario, which keeps it in the physical range.
            let raw: Vec<f64> = x.iter().zip(step.iter()).map(|(xi, s)| xi - s).collect();
            let trial = p.x_of(&p.file(&raw));
            evaluations += 1;
            match p.eval(&trial) {
                Some((rt, rs)) if rt.norm_squared() < cost => {
                    let new_cost = rt.norm_squared();
                    let fell = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    (x, r, resim, cost) = (trial, rt, rs, new_cost);
                    lambda = (lambda / 3.0).max(1e-9);
                    jac = p.jacobian(&x, &r)?;
                    evaluations += 2 * x.len();
                    if fell < COST_TOLERANCE {
                        break 'outer;
                    }
                    break;
                }
                _ => lambda *= 4.0,
            }
        }
    }
    Some(Minimum {
        x,
        r,
        resim,
        jac,
        iterations,
        evaluations,
    })
}

/// The uncertainty at a minimum.
#[derive(Clone)]
struct Spread {
    /// Standard uncertainty of each free parameter, in its unit (infinite: not constrained).
    sigma: Vec<f64>,
    /// Correlation matrix of the estimates.
    corr: DMatrix<f64>,
    /// Their covariance, in the scaled units (rows and columns of unconstrained ones zero).
    cov: DMatrix<f64>,
    /// The anchors whose measured motion's error was carried into it.
    anchors: usize,
}

/// How far each state of an anchor is moved to see what the residuals owe it: depth (m), heave
/// velocity (m/s), pitch (rad), pitch rate (rad/s).
const ANCHOR_STEP: [f64; 4] = [1e-3, 1e-3, 1e-4, 1e-4];

/// `anchors` with state `c` (in [`ANCHOR_STEP`]'s order) of each moved by `by`.
fn moved(anchors: &[Anchor], c: usize, by: f64) -> Vec<Anchor> {
    let mut out = anchors.to_vec();
    for a in &mut out {
        match c {
            0 => a.depth += by,
            1 => a.heave_velocity += by,
            2 => a.pitch += by,
            _ => a.pitch_rate += by,
        }
    }
    out
}

/// The covariance of the estimate from the readings' noise, carried through both ways a
/// reading enters the fit: as a compared sample, and through the motion of the anchor whose
/// local fit it is in. Linearised at the minimum, in units of each signal's noise (taken as
/// independent from reading to reading, with the noise estimated from the log): the estimate's
/// error is `B⁻¹ G ε` with `B = JᵀJ`, `ε` the readings' standardised errors, and
/// `G = JᵀS + JᵀD L`, where `S` picks the compared samples, `L` gives each anchor's motion as a
/// weighted sum of readings ([`LocalFit`]) and `D` is what the residuals owe an anchor's motion
/// (by central differences: every anchor's state moved at once, each residual put down to the
/// anchor of its segment; the gas carried from one segment into the next is the part this
/// leaves out). So the covariance is `B⁻¹ G Gᵀ B⁻¹`.
///
/// Through the anchors a reading's error moves a whole segment of predictions: a heave velocity
/// a few millimetres a second off, carried by the unstable depth for 4 s, is indistinguishable
/// from a change of buoyancy over that segment. Left out (taking every sample for an
/// independent one, `(JᵀJ)⁻¹`), the estimate claims far more certainty than the log holds.
/// A motion that is not a quadratic over an anchor's window biases the anchor's state beyond
/// that noise. The window is narrowed until it is one ([`LocalFit::chosen`], judged on the
/// slope); where a fit's value or slope still parts significantly from the cubic's (even the
/// narrowest window's, or a window cut short by the log's end), that bias, as the cubic
/// difference measures it ([`LocalFit::bias`]), is one more error of that size in `G Gᵀ`.
/// Where the residuals are larger than the noise (a sea the model does not know), the
/// covariance is scaled up by their mean square over the noise's.
fn spread(p: &Problem, min: &Minimum) -> Option<Spread> {
    let (m, n) = (min.r.len(), min.x.len());
    let mut sigma = vec![f64::INFINITY; n];
    let mut corr = DMatrix::zeros(n, n);
    let mut full = DMatrix::zeros(n, n);
    // A column the residuals do not move at all is left out of the inversion.
    let norms: Vec<f64> = (0..n).map(|j| min.jac.column(j).norm()).collect();
    let biggest = norms.iter().copied().fold(0.0, f64::max);
    let live: Vec<usize> = (0..n)
        .filter(|&j| norms[j] > 1e-9 * biggest && norms[j] > 0.0)
        .collect();
    let k = live.len();
    let mut j = DMatrix::zeros(m, k);
    for (c, &col) in live.iter().enumerate() {
        j.set_column(c, &min.jac.column(col));
    }
    // D: the residuals' change per unit of each anchor state, all anchors moved at once.
    let owed: Vec<Option<DVector<f64>>> = std::thread::scope(|sc| {
        let handles: Vec<_> = (0..ANCHOR_STEP.len())
            .map(|c| {
                sc.spawn(move || {
                    let h = ANCHOR_STEP[c];
                    let (up, _) = p.eval_from(&min.x, &moved(&p.anchors, c, h))?;
                    let (down, _) = p.eval_from(&min.x, &moved(&p.anchors, c, -h))?;
                    Some((up - down) / (2.0 * h))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("an anchor state's thread"))
            .collect()
    });
    let owed: Vec<DVector<f64>> = owed.into_iter().collect::<Option<_>>()?;
    // Each residual's segment: the last anchor at or before the instant it is predicted at.
    let starts: Vec<f64> = p.anchors.iter().map(|a| a.t).collect();
    // JᵀD, per anchor and state; and G's columns, per reading of each measured signal.
    let mut jd = vec![
        [
            DVector::<f64>::zeros(k),
            DVector::zeros(k),
            DVector::zeros(k),
            DVector::zeros(k)
        ];
        starts.len()
    ];
    let mut g_depth = DMatrix::<f64>::zeros(k, p.obs.depth.len());
    let mut g_pitch = DMatrix::<f64>::zeros(k, p.obs.pitch_deg.len());
    // The anchors' readings enter in units of their signal's noise (pitch: degrees, its
    // anchor states in radians).
    let noise = [
        Measured::Depth.noise(&p.signals, p.obs),
        Measured::Pitch.noise(&p.signals, p.obs),
    ];
    let scales = [noise[0], noise[1].to_radians()];
    // Each anchor's fits per measured signal, weighing standardised errors.
    let fits: Vec<[Option<LocalFit>; 2]> = p
        .anchor_fits
        .iter()
        .map(|a| {
            [
                Some(a.depth.scaled(scales[0])),
                a.pitch.as_ref().map(|f| f.scaled(scales[1])),
            ]
        })
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut row = 0;
    // The residuals' sum of squares, and what the noise alone would make it.
    let (mut squares, mut expected) = (0.0, 0.0);
    for s in &p.signals {
        let which = s.source as usize;
        for i in p.inside(s) {
            let jr = j.row(row).transpose();
            let g = if which == 0 {
                &mut g_depth
            } else {
                &mut g_pitch
            };
            let mut col = g.column_mut(s.index[i]);
            col += &jr;
            squares += min.r[row] * min.r[row];
            // Its own reading's error, and the anchor's: 1 + 2 (D L)ᵢ,ᵢ + |(D L)ᵢ|².
            expected += 1.0;
            let seg = starts.partition_point(|a| *a <= s.t[i] - s.latency);
            if seg > 0 {
                for (c, d) in owed.iter().enumerate() {
                    jd[seg - 1][c] += &jr * d[row];
                }
                for (w, fit) in fits[seg - 1].iter().enumerate() {
                    let Some(LocalFit {
                        from, value, slope, ..
                    }) = fit
                    else {
                        continue;
                    };
                    let (dv, ds) = (owed[2 * w][row], owed[2 * w + 1][row]);
                    expected += dv * dv * dot(value, value)
                        + 2.0 * dv * ds * dot(value, slope)
                        + ds * ds * dot(slope, slope);
                    if w == which && (*from..from + value.len()).contains(&s.index[i]) {
                        let at = s.index[i] - from;
                        expected += 2.0 * (dv * value[at] + ds * slope[at]);
                    }
                }
            }
            row += 1;
        }
    }
    for (fit, owes) in fits.iter().zip(&jd) {
        for (w, f) in fit.iter().enumerate() {
            let Some(LocalFit {
                from, value, slope, ..
            }) = f
            else {
                continue;
            };
            let g = if w == 0 { &mut g_depth } else { &mut g_pitch };
            for (i, (wv, ws)) in value.iter().zip(slope).enumerate() {
                let mut col = g.column_mut(from + i);
                col += &owes[2 * w] * *wv + &owes[2 * w + 1] * *ws;
            }
        }
    }
    let mut meat = &g_depth * g_depth.transpose() + &g_pitch * g_pitch.transpose();
    // A fit that still parts significantly from the cubic's (a motion no quadratic even over
    // the narrowest window) biases the anchor's measured state beyond the readings' noise:
    // that bias, as the cubic difference shows it, is one more error of that size.
    for (fit, owes) in p.anchor_fits.iter().zip(&jd) {
        let by_signal = [
            Some((&fit.depth, &p.obs.depth, 1.0)),
            fit.pitch
                .as_ref()
                .map(|f| (f, &p.obs.pitch_deg, 1f64.to_radians())),
        ];
        for (w, of) in by_signal.iter().enumerate() {
            let Some((f, signal, unit)) = of else {
                continue;
            };
            let (bv, bs) = f.bias(signal, noise[w]);
            let column = &owes[2 * w] * (bv * unit) + &owes[2 * w + 1] * (bs * unit);
            meat += &column * column.transpose();
        }
    }
    // Residuals larger than the noise makes them say the model leaves something out: the
    // spread scales by how much (the fit itself takes about one square per parameter).
    let excess = if expected > n as f64 {
        (squares / (expected - n as f64)).max(1.0)
    } else {
        1.0
    };
    if let Some(bread) = (j.transpose() * &j).try_inverse() {
        let cov = &bread * meat * &bread * excess;
        for (a, &ka) in live.iter().enumerate() {
            if cov[(a, a)] >= 0.0 {
                sigma[ka] = cov[(a, a)].sqrt() * p.scale[ka];
            }
            for (b, &kb) in live.iter().enumerate() {
                corr[(ka, kb)] = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
                full[(ka, kb)] = cov[(a, b)];
            }
        }
    }
    Some(Spread {
        sigma,
        corr,
        cov: full,
        anchors: starts.len(),
    })
}

/// The motion every [`SEGMENT`] from [`FIRST_SEGMENT`] after `from` (the breakout) to the
/// end, where the log has it, each with the local fits it came from. None is fitted to readings
/// in `bad` (a stuck or disagreeing depth sensor); one is placed just after each such interval
/// instead, on the readings after it. Each fit's window is the widest the motion allows
/// ([`LocalFit::chosen`]), judged against the noise the compared `signals` are weighted by.
fn anchors(
    obs: &Observations,
    signals: &[Compared],
    from: f64,
    end: f64,
    bad: &[(f64, f64)],
    (origin, step): (f64, f64),
) -> (Vec<Anchor>, Vec<AnchorFit>) {
    let h = ANCHOR_HALF_WINDOW;
    let clean = |t: f64| !bad.iter().any(|(a, b)| t + h >= *a && t - h <= *b);
    let mut times = Vec::new();
    let mut t = from + FIRST_SEGMENT;
    while t < end - SEGMENT / 2.0 {
        times.push(t);
        t += SEGMENT;
    }
    // After each, one whose local fit starts a half-window past it: the first readings after a
    // stuck sensor comes back are a jump, not the motion (placed right after the interval, the
    // fit took the jump for a heave velocity and moved the drag by 2 %).
    times.extend(
        bad.iter()
            .map(|(_, b)| b + 2.0 * h)
            .filter(|t| *t > from && *t < end),
    );
    // On the re-simulation's steps: the motion is set where it was measured.
    for t in &mut times {
        *t = origin + ((*t - origin) / step).round() * step;
    }
    times.retain(|t| clean(*t));
    let noise = (
        Measured::Depth.noise(signals, obs),
        Measured::Pitch.noise(signals, obs),
    );
    times.sort_by(f64::total_cmp);
    times
        .into_iter()
        .filter_map(|t| {
            let depth = LocalFit::chosen(&obs.depth, t, noise.0)?;
            let pitch = LocalFit::chosen(&obs.pitch_deg, t, noise.1);
            let (z, dz) = depth.apply(&obs.depth);
            let (p, dp) = pitch
                .as_ref()
                .map_or((0.0, 0.0), |f| f.apply(&obs.pitch_deg));
            let anchor = Anchor {
                t,
                depth: z,
                heave_velocity: dz,
                pitch: p.to_radians(),
                pitch_rate: dp.to_radians(),
            };
            Some((anchor, AnchorFit { depth, pitch }))
        })
        .unzip()
}

/// The readings an anchor's motion was fitted to.
struct AnchorFit {
    /// Its depth and heave velocity (m, m/s) from the depth readings.
    depth: LocalFit,
    /// Its pitch and pitch rate (deg, deg/s) from the pitch readings, when there were enough.
    pitch: Option<LocalFit>,
}

impl AnchorFit {
    /// Whether either fit is narrower than the widest window.
    fn narrowed(&self) -> bool {
        self.depth.half < ANCHOR_HALF_WINDOW
            || self
                .pitch
                .as_ref()
                .is_some_and(|f| f.half < ANCHOR_HALF_WINDOW)
    }
}

/// A quadratic fitted by least squares to the samples of a signal near an instant, as the
/// weights its value and slope there give each sample: both are linear in the readings, which
/// is what lets the uncertainty follow a reading's error through an anchor.
struct LocalFit {
    /// Its half-width, s.
    half: f64,
    /// The samples it is fitted to (indices into the signal).
    from: usize,
    /// Each sample's weight in the value, then in the slope.
    value: Vec<f64>,
    slope: Vec<f64>,
    /// The same weights of a cubic fitted to the same samples (empty when it cannot be): how
    /// far it and the quadratic disagree is the measure of a motion that is not a quadratic
    /// over the window, which biases the quadratic's value and slope.
    cubic_value: Vec<f64>,
    cubic_slope: Vec<f64>,
}

/// The weights a polynomial of `N` terms (degree `N - 1`), fitted by least squares to samples
/// at the times `ts`, gives each sample in its value and in its slope at `t`; `None` when the
/// fit is singular.
fn weights<const N: usize>(ts: &[f64], t: f64) -> Option<(Vec<f64>, Vec<f64>)> {
    let basis = |ti: f64| {
        let d = ti - t;
        let mut b = nalgebra::SVector::<f64, N>::zeros();
        let mut power = 1.0;
        for k in 0..N {
            b[k] = power;
            power *= d;
        }
        b
    };
    let mut a = nalgebra::SMatrix::<f64, N, N>::zeros();
    for &ti in ts {
        let v = basis(ti);
        a += v * v.transpose();
    }
    let inv = a.cholesky()?.inverse();
    Some(
        ts.iter()
            .map(|&ti| {
                let w = inv * basis(ti);
                (w[0], w[1])
            })
            .unzip(),
    )
}

impl LocalFit {
    /// The fit to the samples of `s` within `half` of `t` (`None` with fewer than 5 there, or
    /// samples on one side only).
    fn new(s: &Signal, t: f64, half: f64) -> Option<LocalFit> {
        let lo = s.t.partition_point(|x| *x < t - half);
        let hi = s.t.partition_point(|x| *x <= t + half);
        if hi < lo + 5 || s.t[lo] > t || s.t[hi - 1] < t {
            return None;
        }
        let ts = &s.t[lo..hi];
        let (value, slope) = weights::<3>(ts, t)?;
        let (cubic_value, cubic_slope) = if ts.len() >= 6 {
            weights::<4>(ts, t).unwrap_or_default()
        } else {
            Default::default()
        };
        Some(LocalFit {
            half,
            from: lo,
            value,
            slope,
            cubic_value,
            cubic_slope,
        })
    }

    /// The fit at `t` on the widest of [`ANCHOR_HALF_WINDOWS`] over which the motion is a
    /// quadratic: whose slope the cubic's does not part from by more than [`SIGNIFICANT`]
    /// times what the readings' noise (`noise`) makes that difference; the narrowest when none
    /// is (the controller's answer to a sensor back from a fault, say), whose remaining bias
    /// the uncertainty carries ([`LocalFit::bias`]); where a window has too few readings for
    /// a cubic, the last one that failed, else that window untested. A test and not the least expected square
    /// error: chosen by that, the noise alone took narrower fits where none was needed, and
    /// the estimates on `bench sim` logs spread a third to a half wider.
    fn chosen(s: &Signal, t: f64, noise: f64) -> Option<LocalFit> {
        let mut failed = None;
        for &h in ANCHOR_HALF_WINDOWS.iter().rev() {
            let Some(f) = LocalFit::new(s, t, h) else {
                continue;
            };
            match f.differences(s, noise) {
                Some((_, (d, sd))) if d.abs() > SIGNIFICANT * sd => failed = Some(f),
                Some(_) => return Some(f),
                // Too few readings for a cubic: no narrower window can be judged either, and
                // a window that failed keeps the bias it measured.
                None => return failed.or(Some(f)),
            }
        }
        failed
    }

    /// The same with every weight times `k`.
    fn scaled(&self, k: f64) -> LocalFit {
        let times = |w: &[f64]| w.iter().map(|x| x * k).collect();
        LocalFit {
            half: self.half,
            from: self.from,
            value: times(&self.value),
            slope: times(&self.slope),
            cubic_value: times(&self.cubic_value),
            cubic_slope: times(&self.cubic_slope),
        }
    }

    /// The bias of its value and slope on the readings of `s` that the cubic's difference
    /// shows where it is [`SIGNIFICANT`] against what the readings' noise (`noise`) alone
    /// makes it ([`LocalFit::differences`]): the difference shrunk by the noise's share; none
    /// where it is not significant (a difference the noise could make is not counted twice),
    /// or there is no cubic.
    fn bias(&self, s: &Signal, noise: f64) -> (f64, f64) {
        let shrunk = |(d, sd): (f64, f64)| {
            if d.abs() > SIGNIFICANT * sd {
                d * (1.0 - sd * sd / (d * d)).sqrt()
            } else {
                0.0
            }
        };
        self.differences(s, noise)
            .map_or((0.0, 0.0), |(v, d)| (shrunk(v), shrunk(d)))
    }

    /// The quadratic's value and slope less the cubic's on the readings of `s`, each with the
    /// standard deviation the readings' noise (`noise`) alone gives it (the fits are nested,
    /// so its variance is the cubic's less the quadratic's); `None` when there is no cubic.
    fn differences(&self, s: &Signal, noise: f64) -> Option<((f64, f64), (f64, f64))> {
        if self.cubic_value.is_empty() {
            return None;
        }
        let y = &s.y[self.from..self.from + self.value.len()];
        let difference = |q: &[f64], c: &[f64]| {
            let d: f64 = q.iter().zip(c).zip(y).map(|((q, c), y)| (q - c) * y).sum();
            let var: f64 = q.iter().zip(c).map(|(q, c)| (q - c) * (q - c)).sum();
            (d, var.sqrt() * noise)
        };
        Some((
            difference(&self.value, &self.cubic_value),
            difference(&self.slope, &self.cubic_slope),
        ))
    }

    /// Its value and slope on the readings of `s`.
    fn apply(&self, s: &Signal) -> (f64, f64) {
        let y = &s.y[self.from..self.from + self.value.len()];
        let dot = |w: &[f64]| w.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
        (dot(&self.value), dot(&self.slope))
    }
}

/// The value and the slope at `t` of a quadratic fitted by least squares to the samples of `s`
/// within `half` of it (`None` with fewer than 5 there, or samples on one side only).
pub fn local_fit(s: &Signal, t: f64, half: f64) -> Option<(f64, f64)> {
    Some(LocalFit::new(s, t, half)?.apply(s))
}

/// Fits the parameters to the log, from `prior`'s values. `None` when the log cannot be
/// re-simulated (no valve commands or no depth) or has too few depth samples.
///
/// The release from the seabed is a parameter of its own (starting from the breakout the
/// readings show; the plant finds the instant inside its step, so the residuals move smoothly
/// with it): released by the suction factor instead, the residuals would have a cliff at the
/// true values (a vessel a little heavier, or held a little harder, is not released at all by
/// the recorded inflation, which stopped when the board saw the breakout). The suction factor
/// is then what the fitted release says: the lift over the submerged weight then, less one.
///
/// In two stages, as the physics separates them: the displacement alone first, on the segments
/// after the breakout transient (slow motion, where drag is negligible and the net buoyancy is
/// everything), then every parameter on the whole log from there. Started from the prior at
/// once, the minimiser can settle where a large drag makes up for a wrong buoyancy.
pub fn identify(
    obs: &Observations,
    analysis: &Analysis,
    prior: &ScenarioFile,
) -> Option<Identification> {
    let span = obs.span?;
    // The lift, which is what is compared.
    let lift = (
        span.0,
        analysis
            .arrival
            .map_or(span.1, |t| (t + AFTER_ARRIVAL).min(span.1)),
    );
    let exclude = |kinds: &[&str]| -> Vec<(f64, f64)> {
        analysis
            .anomalies
            .iter()
            .filter(|a| kinds.contains(&a.kind.as_str()))
            .map(|a| (a.t0, a.t1))
            .collect()
    };
    // A stuck depth sensor's readings are left out; a disagreement between the depth sources
    // is not: the bus's readings are dated by the plant's Sync, the board's telemetry when the
    // radio delivered it, so in a fast lockstep run they part on every quick motion and which
    // readings a disagreement took out changed from run to run.
    let bad_depth = exclude(&[&analysis::stuck_kind("depth")]);
    // Up to the anchor after each: before it the re-simulation ran on without one.
    let depth_out: Vec<(f64, f64)> = bad_depth
        .iter()
        .map(|(a, b)| (*a, b + 3.0 * ANCHOR_HALF_WINDOW))
        .collect();
    let pitch_out = exclude(&[&analysis::stuck_kind("attitude")]);
    // The bus's readings of the plant's own sensors are dated when they crossed it, the
    // scenario's latency after they were sampled; a bench recording's carry the instant they
    // were sampled, and the board's telemetry has a latency of its own, unknown: none assumed.
    let latency = |s: &Signal, mark: &str, l: f64| {
        if s.source.contains(mark) && !s.source.starts_with(read::BENCH_SENSOR) {
            l
        } else {
            0.0
        }
    };
    let sensors = &prior.sensors;
    let depth_latency = latency(&obs.depth, "HullPressure", sensors.hull_pressure.latency);
    let pitch_latency = latency(&obs.pitch_deg, "attitude", sensors.attitude.latency);
    let mut signals = vec![compared(
        "depth (m)",
        Measured::Depth,
        obs,
        lift,
        &depth_out,
        depth_latency,
        predicted_depth,
    )?];
    signals.extend(compared(
        "pitch (deg)",
        Measured::Pitch,
        obs,
        lift,
        &pitch_out,
        pitch_latency,
        predicted_pitch,
    ));
    let released = analysis.breakout.detected().or(analysis
        .breakout
        .reported
        .as_ref()
        .map(|(t, _)| *t));
    // The identification's own scenario: released at a time, which is fitted.
    let mut base = prior.clone();
    let mut candidates = vec![
        Param::DragCoefficient,
        Param::Displacement,
        Param::PitchDamping,
    ];
    if let Some(t) = released {
        base.scenario.breakout_mode = BreakoutMode::Time;
        base.scenario.breakout_time = t;
        candidates.push(Param::ReleaseTime);
    }
    let whole = (f64::NEG_INFINITY, lift.1);
    let grid = resim::grid(obs, &base)?;
    let (anchors, anchor_fits) = anchors(
        obs,
        &signals,
        released.unwrap_or(span.0),
        lift.1,
        &bad_depth,
        grid,
    );
    let mut problem = Problem {
        obs,
        base: base.clone(),
        rest: analysis.breakout.rest_depth,
        ascent: &analysis.ascent,
        signals,
        anchors,
        anchor_fits,
        params: Vec::new(),
        scale: Vec::new(),
        window: whole,
    };
    let (r_prior, _) = problem.eval(&[])?;
    let (mut iterations, mut evaluations) = (0, 1);
    let mut fit = |problem: &mut Problem, free: &[Param], window, start: &ScenarioFile| {
        problem.free(free, window);
        let min = minimise(problem, problem.x_of(start))?;
        iterations += min.iterations;
        evaluations += min.evaluations;
        Some((problem.file(&min.x), min))
    };

    let mut start = base.clone();
    if !problem.anchors.is_empty() {
        let after = (problem.anchors[0].t, lift.1);
        (start, _) = fit(&mut problem, &[Param::Displacement], after, &start)?;
    }
    let (all, all_min) = fit(&mut problem, &candidates, whole, &start)?;
    let all_spread = spread(&problem, &all_min)?;
    // What the log does not determine is put back to the prior and the rest fitted again.
    let free: Vec<Param> = candidates
        .iter()
        .enumerate()
        .filter(|(i, p)| p.determined(p.get(&all), all_spread.sigma[*i]))
        .map(|(_, p)| *p)
        .collect();
    let (fitted, last, last_spread) = if free.len() == candidates.len() {
        (all, all_min, all_spread.clone())
    } else {
        let mut from = base.clone();
        for p in &free {
            p.set(&mut from, p.get(&all));
        }
        let (fitted, last) = fit(&mut problem, &free, whole, &from)?;
        let spread = spread(&problem, &last)?;
        evaluations += 2 * ANCHOR_STEP.len();
        (fitted, last, spread)
    };
    evaluations += 2 * ANCHOR_STEP.len();
    let mut params: Vec<Fitted> = candidates
        .iter()
        .enumerate()
        .map(|(i, &p)| match free.iter().position(|q| *q == p) {
            Some(k) => Fitted {
                param: p,
                prior: p.get(&base),
                value: p.get(&fitted),
                sigma: last_spread.sigma[k],
                observable: true,
            },
            // Reported with the uncertainty it had when every parameter was fitted.
            None => Fitted {
                param: p,
                prior: p.get(&base),
                value: p.get(&base),
                sigma: all_spread.sigma[i],
                observable: false,
            },
        })
        .collect();
    if prior.scenario.breakout_mode == BreakoutMode::Force && free.contains(&Param::ReleaseTime) {
        params.extend(suction(&problem, &last, &last_spread, prior));
    }
    let mut correlated = Vec::new();
    for a in 0..free.len() {
        for b in a + 1..free.len() {
            let c = last_spread.corr[(a, b)];
            if c.abs() > 0.9 {
                correlated.push((free[a], free[b], c));
            }
        }
    }
    let mut signal_fits = Vec::new();
    let mut i = 0;
    for s in &problem.signals {
        let k = problem.inside(s).len();
        let unweighted = |v: &DVector<f64>| -> Vec<f64> {
            v.as_slice()[i..i + k].iter().map(|e| e * s.noise).collect()
        };
        signal_fits.push(SignalFit {
            name: s.name.to_string(),
            samples: k,
            excluded: s.excluded,
            noise: s.noise,
            rms_before: rms(&unweighted(&r_prior)),
            rms_after: rms(&unweighted(&last.r)),
        });
        i += k;
    }
    Some(Identification {
        scenario: scenario_of(prior, &params, &problem, span),
        params,
        signals: signal_fits,
        correlated,
        segments: problem.anchors.len() + 1,
        iterations,
        evaluations,
        anchors: last_spread.anchors,
        narrowed: problem.anchor_fits.iter().filter(|a| a.narrowed()).count(),
        compared: lift,
        resim: last.resim,
    })
}

/// The suction factor the fitted release says, with its uncertainty from the fitted
/// parameters' covariance (its gradient by differences, on re-simulations to the release).
fn suction(p: &Problem, min: &Minimum, sp: &Spread, prior: &ScenarioFile) -> Option<Fitted> {
    let short = |x: &[f64]| -> Option<f64> {
        let f = p.file(x);
        let seg = Segmented {
            until: f.scenario.breakout_time + 0.01,
            anchors: &[],
        };
        let r = resim::resimulate_until(p.obs, &f, p.rest, p.ascent, seg)?;
        Some(r.release_lift_ratio? - 1.0)
    };
    let value = short(&min.x)?;
    let n = min.x.len();
    let mut g = DVector::zeros(n);
    for j in 0..n {
        let (mut up, mut down) = (min.x.clone(), min.x.clone());
        up[j] += DIFF_STEP;
        down[j] -= DIFF_STEP;
        g[j] = (short(&up)? - short(&down)?) / (2.0 * DIFF_STEP);
    }
    let var = (g.transpose() * &sp.cov * &g)[(0, 0)];
    let sigma = if sp.sigma.iter().all(|s| s.is_finite()) {
        var.max(0.0).sqrt()
    } else {
        f64::INFINITY
    };
    Some(Fitted {
        param: Param::SuctionFactor,
        prior: prior.scenario.k_p,
        value,
        sigma,
        observable: Param::SuctionFactor.determined(value, sigma),
    })
}

/// The field case as a scenario `bench sim` runs: the prior with the fitted values (the
/// suction factor's breakout in force mode, the fitted release in time mode), the log's resting
/// depth as the seabed, and the log's length.
fn scenario_of(
    prior: &ScenarioFile,
    params: &[Fitted],
    p: &Problem,
    span: (f64, f64),
) -> ScenarioFile {
    let mut f = prior.clone();
    for q in params.iter().filter(|q| q.observable) {
        match q.param {
            Param::ReleaseTime if prior.scenario.breakout_mode == BreakoutMode::Time => {
                f.scenario.breakout_time = q.value;
            }
            Param::ReleaseTime => {}
            other => other.set(&mut f, q.value),
        }
    }
    if let Some(rest) = p.rest {
        f.scenario.seabed_depth = rest;
    }
    f.scenario.duration = (span.1 - span.0.max(0.0)).max(1.0);
    f.scenario.name = format!("{}-fitted", prior.scenario.name);
    f.faults.clear();
    f.expect = None;
    f
}

fn predicted_depth(r: &Resim) -> &Signal {
    &r.depth
}

fn predicted_pitch(r: &Resim) -> &Signal {
    &r.pitch_deg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_local_quadratic_gives_the_value_and_slope_of_a_quadratic() {
        let mut s = Signal::default();
        for i in 0..=40 {
            let t = 10.0 + i as f64 * 0.05;
            s.push("q", t, 2.0 + 0.5 * (t - 11.0) - 0.3 * (t - 11.0).powi(2));
        }
        let (v, d) = local_fit(&s, 11.0, 0.6).unwrap();
        assert!((v - 2.0).abs() < 1e-9 && (d - 0.5).abs() < 1e-9, "{v} {d}");
        // Samples on one side only: no estimate.
        assert_eq!(local_fit(&s, 9.9, 0.6), None);
    }

    #[test]
    fn a_local_fit_sees_its_bias_on_a_cubic_and_none_on_a_quadratic_or_noise_alone() {
        let samples = |f: &dyn Fn(f64) -> f64| {
            let mut s = Signal::default();
            for i in 0..=60 {
                let t = 10.0 + i as f64 * 0.05;
                s.push("q", t, f(t - 11.5));
            }
            s
        };
        let fit = |s: &Signal| LocalFit::new(s, 11.5, 1.5).unwrap();
        // A cubic c d³: the quadratic's slope takes in about 3/5 c h² of it, its value nothing.
        let cubic = samples(&|d| 2.0 + 0.5 * d + 0.4 * d * d * d);
        let (bv, bs) = fit(&cubic).bias(&cubic, 1e-6);
        let (_, slope) = fit(&cubic).apply(&cubic);
        assert!(bv.abs() < 1e-9, "{bv}");
        assert!(
            (bs - (slope - 0.5)).abs() < 1e-6 && bs > 0.3,
            "{bs} {slope}"
        );
        let quadratic = samples(&|d| 2.0 + 0.5 * d - 0.3 * d * d);
        let (bv, bs) = fit(&quadratic).bias(&quadratic, 1e-6);
        assert!(bv.abs() < 1e-12 && bs.abs() < 1e-12, "{bv} {bs}");
        // Uniform noise (fixed seed) of the size the fit is told of: the difference is the
        // noise's, within three of its standard deviations, so no bias is counted.
        let sd = 0.02 / 12f64.sqrt();
        let mut rng = 12345u64;
        let mut noisy = Signal::default();
        for i in 0..=60 {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            noisy.push("q", 10.0 + i as f64 * 0.05, 2.0 + 0.02 * u);
        }
        let f = fit(&noisy);
        let ((dv, sv), (ds, ss)) = f.differences(&noisy, sd).unwrap();
        assert!(
            dv.abs() < 3.0 * sv && ds.abs() < 3.0 * ss,
            "{dv} {sv} {ds} {ss}"
        );
        assert_eq!(f.bias(&noisy, sd), (0.0, 0.0));
    }

    #[test]
    fn a_sparse_signal_keeps_the_window_whose_bias_was_measured() {
        // 2 Hz: seven readings over 3 s, five over 2 s (too few for a cubic). A turning motion
        // fails the widest window's test; the narrower one cannot be judged, so the widest is
        // kept with the bias it measured rather than an untested fit counted as unbiased.
        let mut s = Signal::default();
        for i in 0..=6 {
            let d = i as f64 * 0.5 - 1.5;
            s.push("q", 11.5 + d, 20.0 + 0.05 * d + 0.05 * d * d * d);
        }
        let f = LocalFit::chosen(&s, 11.5, 1e-4).unwrap();
        assert_eq!(f.half, ANCHOR_HALF_WINDOW);
        assert!(f.bias(&s, 1e-4).1 > 0.01, "{:?}", f.bias(&s, 1e-4));
    }

    #[test]
    fn the_anchor_windows_widen_to_the_widest() {
        assert!(ANCHOR_HALF_WINDOWS.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(ANCHOR_HALF_WINDOWS.last(), Some(&ANCHOR_HALF_WINDOW));
    }

    #[test]
    fn an_anchor_fit_narrows_only_where_the_motion_is_not_a_quadratic() {
        // 20 Hz for 3 s around 11.5 s, with noise of 5 mm (fixed seed).
        let mut rng = 99u64;
        let sd = 0.005;
        let samples = |f: &dyn Fn(f64) -> f64, rng: &mut u64| {
            let mut s = Signal::default();
            for i in 0..=60 {
                let t = 10.0 + i as f64 * 0.05;
                // The sum of 12 uniforms less 6: about normal, of unit spread.
                let n: f64 = (0..12)
                    .map(|_| {
                        *rng = rng
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (*rng >> 11) as f64 / (1u64 << 53) as f64
                    })
                    .sum::<f64>()
                    - 6.0;
                s.push("q", t, f(t - 11.5) + sd * n);
            }
            s
        };
        let widest = 61;
        let quadratic = samples(&|d| 20.0 + 0.05 * d - 0.02 * d * d, &mut rng);
        let f = LocalFit::chosen(&quadratic, 11.5, sd).unwrap();
        assert_eq!(f.value.len(), widest);
        // A motion that turns hard within the window (a cubic of 0.05 m/s3): a narrower fit,
        // whose slope is nearer the truth (0.05) than the widest's.
        let turning = samples(&|d| 20.0 + 0.05 * d + 0.05 * d * d * d, &mut rng);
        let f = LocalFit::chosen(&turning, 11.5, sd).unwrap();
        assert!(f.value.len() < widest, "{}", f.value.len());
        let wide = LocalFit::new(&turning, 11.5, ANCHOR_HALF_WINDOW).unwrap();
        let (_, narrow_slope) = f.apply(&turning);
        let (_, wide_slope) = wide.apply(&turning);
        assert!(
            (narrow_slope - 0.05).abs() < (wide_slope - 0.05).abs(),
            "{narrow_slope} {wide_slope}"
        );
    }

    #[test]
    fn a_parameter_is_determined_only_when_its_uncertainty_is_small() {
        assert!(Param::DragCoefficient.determined(1.5, 0.1));
        assert!(!Param::DragCoefficient.determined(1.5, 0.5));
        assert!(!Param::Displacement.determined(6.1, f64::INFINITY));
        assert!(Param::ReleaseTime.determined(100.0, 0.5));
        assert!(!Param::ReleaseTime.determined(100.0, 2.0));
    }

    #[test]
    fn the_noise_estimate_ignores_a_slow_trend() {
        // A ramp with alternating ±1 mm: the successive differences are 2 mm apart from the
        // ramp's 0.1 mm; the estimate is of the noise, not of the motion.
        let y: Vec<f64> = (0..1000)
            .map(|i| i as f64 * 1e-4 + if i % 2 == 0 { 1e-3 } else { -1e-3 })
            .collect();
        let n = noise_of(&y);
        assert!(n > 1e-3 && n < 2.5e-3, "{n}");
    }
}
