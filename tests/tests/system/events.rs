//! The plant's discrete events (MODEL.md sections 2 and 3): breakout in force and time mode,
//! the relief valve at capacity, landing back on the seabed, and the surface breach.

use crate::common;

use common::*;
use plant_sim::config::BreakoutMode;
use plant_sim::model::ix;
use plant_sim::{EventKind, Plant, ScenarioFile};
use protocols::time::SimTime;

/// The breakout event of a step, if any: `(time, lift_ratio, suction)`.
fn breakout_of(s: &Step) -> Option<(SimTime, f64, bool)> {
    s.events.iter().find_map(|e| match e.kind {
        EventKind::Breakout {
            lift_ratio,
            suction,
        } => Some((e.time, lift_ratio, suction)),
        _ => None,
    })
}

/// Fills a vessel resting on the seabed at `flow` until it breaks out; returns the step.
fn fill_until_breakout(file: &ScenarioFile, flow: f64, max_s: f64) -> Step {
    let mut plant = Plant::new(file);
    assert!(plant.on_seabed());
    let max_steps = (max_s / file.scenario.plant_step) as u64;
    step_until(&mut plant, &valves(flow, 0.0), max_steps, |s| {
        if breakout_of(s).is_none() {
            assert!(s.after.on_seabed, "released without a Breakout event");
            assert_eq!(s.state[ix::W], 0.0, "held: w = 0");
            assert_eq!(s.state[ix::Q], 0.0, "held: q = 0");
            assert_eq!(s.state[ix::Z], file.scenario.seabed_depth);
            false
        } else {
            true
        }
    })
    .expect("no breakout")
}

#[test]
fn force_mode_breaks_out_at_exactly_one_plus_k_p_times_g() {
    let file = defaults();
    assert_eq!(file.scenario.breakout_mode, BreakoutMode::Force);
    assert_eq!(file.scenario.k_p, 0.3);
    let s = fill_until_breakout(&file, 0.15, 150.0);
    let (t, ratio, suction) = breakout_of(&s).unwrap();
    assert!(suction, "the first release breaks the suction");
    assert!((ratio - 1.3).abs() < 1e-6, "lift ratio at breakout {ratio}");
    // One step before, still held and short of 1.3 G.
    let b = &s.before;
    assert!(b.on_seabed);
    assert!(
        b.lift < 1.3 * b.submerged_weight,
        "{} G",
        b.lift / b.submerged_weight
    );
    assert!(b.lift > 1.29 * b.submerged_weight);
    assert!(!s.after.on_seabed);
    // The event lies inside the step.
    assert!(
        t > b.time && t <= s.after.time,
        "{t} not in ({}, {}]",
        b.time,
        s.after.time
    );
    // With 0.15 Nm3/s (valve lag 0.2 s) 1.3 G at 30 m needs about 15 Nm3: about 100 s (MODEL.md
    // section 1).
    let secs = t.as_secs_f64();
    assert!((95.0..105.0).contains(&secs), "breakout at {secs} s");
    // Once free it accelerates upward.
    assert!(s.after.heave_accel < 0.0);
}

#[test]
fn force_mode_follows_k_p() {
    for k_p in [0.0, 0.1, 0.6] {
        let mut file = defaults();
        file.scenario.k_p = k_p;
        let s = fill_until_breakout(&file, 0.3, 150.0);
        let (_, ratio, _) = breakout_of(&s).unwrap();
        assert!(
            (ratio - (1.0 + k_p)).abs() < 1e-6,
            "k_p {k_p}: ratio {ratio}"
        );
        assert!(s.before.lift < (1.0 + k_p) * s.before.submerged_weight);
    }
}

#[test]
fn time_mode_breaks_out_at_t_breakout_when_lift_exceeds_g_then() {
    // The paper's case 1 at 30 m: 0.15 Nm3/s, breakout at 100 s, lift about 1.3 G then.
    let mut file = defaults();
    file.scenario.breakout_mode = BreakoutMode::Time;
    file.scenario.breakout_time = 100.0;
    let s = fill_until_breakout(&file, 0.15, 150.0);
    let (t, ratio, suction) = breakout_of(&s).unwrap();
    assert!(suction);
    assert_eq!(t, SimTime::from_secs_f64(100.0), "released at t_breakout");
    // Time mode ignores k_p: the lift passed 1.3 G at about 97 s and the vessel stayed held.
    let m = plant_sim::Model::new(&file);
    let n100 = 0.15 * (100.0 - m.tau_valve * (1.0 - (-100.0 / m.tau_valve).exp()));
    let f = m.forces(&state(0.0, 0.0, 30.0, 0.0, n100));
    let expect = f.lift / f.submerged_weight;
    assert!(expect > 1.3);
    assert!(
        (ratio - expect).abs() < 1e-6,
        "lift ratio {ratio}, expected {expect}"
    );
    // One 1 ms step earlier.
    assert!((s.before.gas_free - (n100 - 0.15e-3)).abs() < 1e-6);
    assert!(s.before.on_seabed && s.before.lift > 1.3 * s.before.submerged_weight);
}

#[test]
fn time_mode_waits_for_lift_above_g_when_t_breakout_comes_too_early() {
    let mut file = defaults();
    file.scenario.breakout_mode = BreakoutMode::Time;
    file.scenario.breakout_time = 20.0;
    let flow = 0.15;
    let s = fill_until_breakout(&file, flow, 150.0);
    let (t, ratio, _) = breakout_of(&s).unwrap();
    assert!(
        (ratio - 1.0).abs() < 1e-6,
        "released as soon as lift > G: ratio {ratio}"
    );
    assert!(s.before.lift <= s.before.submerged_weight);
    // n(t) = f (t - tau (1 - exp(-t / tau))) reaches the neutral free gas at about
    // n_n / f + tau.
    let m = plant_sim::Model::new(&file);
    let z = file.scenario.seabed_depth;
    let n_n = free_gas_for_volume(&m, z, m.neutral_volume(z));
    let expect = n_n / flow + m.tau_valve;
    let secs = t.as_secs_f64();
    assert!(secs > 20.0);
    assert!(
        (secs - expect).abs() < 0.01,
        "breakout at {secs} s, expected {expect} s"
    );
}

#[test]
fn filling_past_capacity_opens_the_relief_valve_and_spills() {
    // Held (k_p large, so it never breaks out) and filling at the most the valve gives, from
    // just below the capacity at 10 m.
    let mut file = defaults();
    file.scenario.seabed_depth = 10.0;
    file.scenario.k_p = 100.0;
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let cap = m.capacity_free_gas(10.0);
    let mut x = state(0.0, 0.0, 10.0, 0.0, cap - 0.5);
    x[ix::FILL] = 0.3;
    plant.set_state(x, true);
    let mut opened = Vec::new();
    for _ in 0..10_000 {
        let out = plant.step(&valves(0.3, 0.0));
        for e in out.events {
            assert!(
                !matches!(e.kind, EventKind::Breakout { .. }),
                "k_p = 100 holds it"
            );
            if e.kind == EventKind::ReliefOpened {
                opened.push(e.time);
            }
        }
        let t = plant.truth();
        assert!(t.gas_volume <= m.v_cap, "V {} above V_cap", t.gas_volume);
    }
    assert_eq!(opened.len(), 1, "relief opened once: {opened:?}");
    // 0.5 Nm3 at 0.3 Nm3/s: about 1.67 s.
    let t_open = opened[0].as_secs_f64();
    assert!((t_open - 0.5 / 0.3).abs() < 0.01, "opened at {t_open} s");
    let t = plant.truth();
    assert!(t.relief_open);
    assert_eq!(t.gas_volume, m.v_cap);
    assert!((t.gas_free - cap).abs() < 1e-9);
    // Everything filled beyond the first 0.5 Nm3 went over the side.
    let filled = t.gas_filled;
    assert!((filled - 3.0).abs() < 1e-6, "filled {filled}");
    assert!(
        (t.gas_spilled - (filled - 0.5)).abs() < 1e-9,
        "spilled {} of {}",
        t.gas_spilled,
        filled - 0.5
    );
    // The bag sensor reports the relief open and a full bag.
    let mut seen = false;
    for _ in 0..500 {
        let out = plant.step(&valves(0.3, 0.0));
        for r in out.readings {
            if let protocols::sensor::Measurement::BagStatus {
                relief_open,
                fill_fraction,
                ..
            } = r.value
            {
                assert!(relief_open);
                assert!(fill_fraction > 0.99);
                seen = true;
            }
        }
    }
    assert!(seen, "no bag reading in 0.5 s");
    // Shut the fill: the relief closes once the valve has closed.
    let events = run_for(&mut plant, &valves(0.0, 0.0), 10.0);
    assert!(
        events.iter().any(|e| e.kind == EventKind::ReliefClosed),
        "{events:?}"
    );
    assert!(!plant.truth().relief_open);
}

#[test]
fn heavy_vessel_lands_rests_and_leaves_again_without_suction() {
    let file = defaults();
    let z_bed = file.scenario.seabed_depth;
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    // Half the neutral gas, free, 2 m above the seabed, a little pitched.
    let n = 0.5 * free_gas_for_volume(&m, z_bed - 2.0, m.neutral_volume(z_bed - 2.0));
    plant.set_state(state(0.0, 0.0, z_bed - 2.0, 0.02, n), false);
    let landed = step_until(&mut plant, &valves(0.0, 0.0), 60_000, |s| {
        s.events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Landed { .. }))
    })
    .expect("never landed");
    let speed = landed
        .events
        .iter()
        .find_map(|e| match e.kind {
            EventKind::Landed { speed } => Some(speed),
            _ => None,
        })
        .unwrap();
    assert!(speed > 0.1, "touchdown speed {speed}");
    assert!(landed.before.heave_velocity > 0.0 && !landed.before.on_seabed);
    // Settled flat at the seabed.
    let rest = |p: &Plant| {
        let t = p.truth();
        assert!(t.on_seabed);
        assert_eq!(t.depth, z_bed);
        assert_eq!(t.heave_velocity, 0.0);
        assert_eq!(t.pitch_rate, 0.0);
        assert_eq!(t.pitch, file.scenario.initial_pitch_deg.to_radians());
    };
    rest(&plant);
    let events = run_for(&mut plant, &valves(0.0, 0.0), 5.0);
    assert!(events.is_empty(), "{events:?}");
    rest(&plant);
    // Now fill: it leaves as soon as the lift exceeds G, with no suction.
    let s = step_until(&mut plant, &valves(0.3, 0.0), 100_000, |s| {
        breakout_of(s).is_some()
    })
    .expect("never left the seabed again");
    let (_, ratio, suction) = breakout_of(&s).unwrap();
    assert!(!suction, "no suction after a landing");
    assert!((ratio - 1.0).abs() < 1e-6, "lift ratio {ratio}, expected 1");
    assert!(s.before.lift <= s.before.submerged_weight && s.before.on_seabed);
}

#[test]
fn over_inflated_vessel_breaches_purges_sinks_back_and_fails() {
    let file = defaults();
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let z0 = 4.0;
    let n0 = 2.0 * free_gas_for_volume(&m, z0, m.neutral_volume(z0));
    assert!(n0 < m.v_cap, "below capacity even at the surface");
    plant.set_state(state(0.0, 0.0, z0, 0.0, n0), false);
    let mut judge = bench::judge::Judge::new(&file);
    let mut breached_at = None;
    let mut samples = Vec::new();
    let mut max_depth_after: f64 = f64::MIN;
    let mut landed_after_breach = false;
    for _ in 0..40_000 {
        let before = plant.truth();
        let out = plant.step(&valves(0.0, 0.0));
        let now = out.time;
        judge.step(now, out.state);
        for e in out.events {
            judge.plant_event(e);
            if e.kind == EventKind::Breached {
                assert!(breached_at.is_none(), "Breached fires once");
                assert!(out.state[ix::Z] <= file.environment.breach_depth);
                assert!(before.depth > file.environment.breach_depth);
                breached_at = Some((now, out.state[ix::N]));
            }
            if matches!(e.kind, EventKind::Landed { .. }) {
                assert!(breached_at.is_some(), "landed before the breach");
                landed_after_breach = true;
            }
        }
        let t = plant.truth();
        if let Some((tb, _)) = breached_at {
            assert!(t.breached);
            samples.push((now.as_nanos() - tb.as_nanos(), t.gas_free));
            max_depth_after = max_depth_after.max(t.depth);
        } else {
            assert!(!t.breached);
        }
    }
    let (tb, nb) = breached_at.expect("never breached");
    assert!(tb.as_secs_f64() < 20.0, "breached at {tb}");
    assert_eq!(nb, n0, "no gas lost before the breach");
    // Purge: n falls as exp(-t / 2 s).
    let marks = [1, 2, 4, 8].map(|s: u64| s * 1_000_000_000);
    let purge: Vec<_> = samples
        .iter()
        .filter(|(dt, _)| marks.contains(dt))
        .collect();
    assert_eq!(purge.len(), marks.len());
    for &&(dt, n) in &purge {
        let dt = dt as f64 * 1e-9;
        let tau = dt / (nb / n).ln();
        assert!(
            (tau - 2.0).abs() < 0.02,
            "{dt} s after the breach n = {n}: time constant {tau} s"
        );
    }
    assert!(samples.last().unwrap().1 < 1e-3 * nb);
    // Without gas it sinks back, all the way to the seabed.
    let t = plant.truth();
    assert_eq!(max_depth_after, file.scenario.seabed_depth);
    assert!(t.on_seabed && landed_after_breach, "sank back and landed");
    // The judge fails the run for the breach.
    let summary = judge.finish(&plant.truth());
    assert!(!summary.pass);
    assert_eq!(summary.breach_time, Some(tb.as_secs_f64()));
    assert_eq!(summary.landings, 1);
    assert!(
        summary.failures.iter().any(|f| f.contains("breach")),
        "{:?}",
        summary.failures
    );
}

#[test]
fn after_a_suction_breakout_and_a_landing_the_next_release_needs_only_g() {
    let file = defaults();
    let mut plant = Plant::new(&file);
    // Break the suction at 1.3 G.
    let first = step_until(&mut plant, &valves(0.3, 0.0), 100_000, |s| {
        breakout_of(s).is_some()
    })
    .expect("first breakout");
    let (_, ratio, suction) = breakout_of(&first).unwrap();
    assert!(suction && (ratio - 1.3).abs() < 1e-6, "{ratio} {suction}");
    // Dump everything: it falls back and lands.
    step_until(&mut plant, &valves(0.0, 3.0), 100_000, |s| {
        s.events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Landed { .. }))
    })
    .expect("landed again");
    assert!(plant.on_seabed());
    // Refill: released at G, no suction this time.
    let again = step_until(&mut plant, &valves(0.3, 0.0), 100_000, |s| {
        breakout_of(s).is_some()
    })
    .expect("second breakout");
    let (_, ratio, suction) = breakout_of(&again).unwrap();
    assert!(!suction, "suction broke at the first release");
    assert!((ratio - 1.0).abs() < 1e-6, "second release at {ratio} G");
}
