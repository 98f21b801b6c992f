//! A run's outcome as lines for the terminal.

use super::Outcome;

/// The gateway's part of the run as lines for the terminal.
pub fn gateway_text(o: &Outcome) -> Option<String> {
    let g = o.gateway.as_ref()?;
    let mut s = String::new();
    if let Some(t) = g.died_at {
        s += &format!(
            "gateway DIED during the run at {t} ({}): the surface view stops there\n",
            g.exit
        );
    } else if g.killed {
        s += &format!(
            "gateway did not stop on SIGTERM and was killed ({})\n",
            g.exit
        );
    } else {
        s += &format!("gateway stopped on SIGTERM: {}\n", g.exit);
    }
    if let Some(r) = &g.radio {
        s += &format!(
            "gateway MAVLink: {} frames forwarded to the bench{}\n",
            r.forwarded_frames,
            match g.all_forwarded {
                Some(true) => format!(
                    ", every one of the {} the board sent; {} from the gateway to the board",
                    r.board_frames, r.to_board_frames
                ),
                Some(false) => format!(
                    " of the {} the board sent (NOT all: the STATUSTEXTs may be incomplete; {} bytes dropped on the relay); {} from the gateway to the board",
                    r.board_frames, r.relay_dropped_bytes, r.to_board_frames
                ),
                None => String::new(),
            }
        );
    }
    s += &format!(
        "gateway files: config {}, output {}",
        g.config.display(),
        g.log.display()
    );
    if g.mcap.is_empty() {
        s += ", no MCAP file";
    }
    for m in &g.mcap {
        s += &format!(", MCAP {}", m.display());
    }
    Some(s)
}

/// The timing figures as lines for the terminal.
pub fn timing_text(o: &Outcome) -> String {
    let t = &o.timing;
    let ms = |ns: u64| ns as f64 * 1e-6;
    let mut s = format!(
        "{:.1} s simulated in {:.2} s wall: {:.1} x real time, {} steps judged\n",
        o.summary.duration, t.wall_seconds, t.speed, o.steps
    );
    s += &format!(
        "{} p50/p99/max: {:.4}/{:.4}/{:.4} ms\n",
        if t.realtime || t.per_step {
            "step execution"
        } else {
            "plant work per instant (its steps and frames)"
        },
        ms(t.step_exec.p50),
        ms(t.step_exec.p99),
        ms(t.step_exec.max)
    );
    if t.realtime {
        s += &format!(
            "sensor frame send jitter p50/p99/max: {:.4}/{:.4}/{:.4} ms, overruns {}; the plant {} SCHED_FIFO, memory {}\n",
            ms(t.send_jitter.p50),
            ms(t.send_jitter.p99),
            ms(t.send_jitter.max),
            t.overruns,
            if t.sched_fifo { "under" } else { "not under" },
            if t.memory_locked {
                "locked"
            } else {
                "not locked"
            }
        );
    } else {
        s += &format!(
            "lockstep ({}) round trip p50/p99/max: {:.4}/{:.4}/{:.4} ms, {} round trips ({:.1} per simulated second), answer timeouts {}\n",
            if t.per_step {
                "per step"
            } else {
                "event-driven"
            },
            ms(t.round_trip.p50),
            ms(t.round_trip.p99),
            ms(t.round_trip.max),
            t.round_trip.count,
            t.round_trip.count as f64 / o.summary.duration.max(1e-9),
            t.answer_timeouts
        );
    }
    s += &format!(
        "bus: {} frames seen ({} sensor, {} sync, {} command, {} status), {} undecodable, {} dropped for the bench, {} dropped in all; fail-safe engaged {} times",
        o.bus.frames,
        o.bus.sensor_frames,
        o.bus.syncs,
        o.bus.commands,
        o.bus.statuses,
        o.bus.undecodable,
        o.bus.dropped_for_bench,
        o.bus.dropped_total,
        o.device.failsafe_engaged
    );
    for e in &o.device_events {
        s += &format!("\nplant at {}: {:?}", e.time, e.kind);
    }
    s += &format!(
        "\nplant links: CAN {} frames lost out, {} lost in, {} error frames counted; NMEA {} sentences ({} intact) in {} bytes ({} lost, {} corrupted)",
        o.device.can_lost_out,
        o.device.can_lost_in,
        o.device.error_frames,
        o.device.nmea_sentences,
        o.device.nmea_intact,
        o.device.nmea_bytes,
        o.device.nmea_bytes_lost,
        o.device.nmea_bytes_corrupted
    );
    s += &format!(
        "\nat the board: NMEA {} sentences arrived intact, {} bad checksum, {} malformed, {} bytes; MAVLink {} bytes from the board",
        o.nmea.sentences, o.nmea.bad_checksum, o.nmea.malformed, o.nmea.bytes, o.mavlink_bytes
    );
    s
}
