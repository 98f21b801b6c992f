//! The board's MAVLink side: the periodic streams to the surface (heartbeat, telemetry,
//! attitude, pressure), its texts, signing of what it sends, and the salvage commands it takes
//! (`COMMAND_LONG`), answered with a `COMMAND_ACK` built from raw fields.

use protocols::mavlink::dialect::salvage;
use protocols::mavlink::{self as mav, FrameRef, Header, RawFrame, Timestamp, Verdict};
use protocols::sensor::SensorId;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

use super::{Board, BoardEvent, ms};
use crate::board::{phase, telemetry};
use crate::controller::{Request, RequestOutcome};

/// `COMMAND_LONG`'s message id: the only message the board acts on.
const COMMAND_LONG: u32 = 76;
/// `COMMAND_ACK`'s message id.
const COMMAND_ACK: u32 = 77;

impl Board {
    pub(super) fn mavlink_periodic(&mut self, now: SimTime) {
        let c = &self.cfg.mavlink;
        let (hb, tel, att, pr) = (
            c.heartbeat_period_ns,
            c.telemetry_period_ns,
            c.attitude_period_ns,
            c.pressure_period_ns,
        );
        self.mav_clock = now;
        if now >= self.next_mav_heartbeat {
            self.next_mav_heartbeat = now.plus_nanos(hb);
            self.send_mav_heartbeat();
        }
        if now >= self.next_telemetry {
            self.next_telemetry = now.plus_nanos(tel);
            let m = self.telemetry(now);
            self.send_mav(&m);
        }
        if now >= self.next_attitude {
            self.next_attitude = now.plus_nanos(att);
            let l = &self.latest;
            // The inclinometer has no rate: on the backup, the controller's estimate.
            let pitch_rate = if self.ctrl.using_backup(SensorId::Attitude) {
                self.last_output.estimate.pitch_rate
            } else {
                l.pitch_rate
            };
            let m = salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA {
                time_boot_ms: ms(now),
                roll: l.roll as f32,
                pitch: l.pitch as f32,
                yaw: 0.0,
                rollspeed: 0.0,
                pitchspeed: pitch_rate as f32,
                yawspeed: 0.0,
            });
            self.send_mav(&m);
        }
        if now >= self.next_pressure {
            self.next_pressure = now.plus_nanos(pr);
            let l = &self.latest;
            let p = l.hull_pressure.unwrap_or(self.cfg.p_atm);
            let m = salvage::MavMessage::SCALED_PRESSURE(salvage::SCALED_PRESSURE_DATA {
                time_boot_ms: ms(now),
                press_abs: (p / 100.0) as f32,
                press_diff: ((p - self.cfg.p_atm) / 100.0) as f32,
                temperature: l
                    .water_celsius
                    .map_or(0, |c| (c * 100.0).round().clamp(-32768.0, 32767.0) as i16),
                temperature_press_diff: 0,
            });
            self.send_mav(&m);
        }
    }

    fn telemetry(&self, now: SimTime) -> salvage::MavMessage {
        let o = &self.last_output;
        let mut alarms = salvage::SalvageAlarm::empty();
        if self.alarms.sensor_stale {
            alarms |= salvage::SalvageAlarm::SALVAGE_ALARM_SENSOR_STALE;
        }
        if self.alarms.supply_low || self.latest.supply_left.is_some_and(|s| s <= 0.0) {
            alarms |= salvage::SalvageAlarm::SALVAGE_ALARM_SUPPLY_EXHAUSTED;
        }
        if self.latest.relief_open {
            alarms |= salvage::SalvageAlarm::SALVAGE_ALARM_RELIEF_OPEN;
        }
        let phase = phase::to_mavlink(o.phase, self.abort_dump.is_some());
        let frac = |v: f64, max: f64| if max > 0.0 { (v / max) as f32 } else { 0.0 };
        salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
            time_boot_ms: ms(now),
            depth: o.estimate.depth as f32,
            depth_rate: o.estimate.heave_velocity as f32,
            target_depth: self.ctrl.target_depth().unwrap_or(o.depth_ref) as f32,
            pitch: o.estimate.pitch as f32,
            pitch_rate: o.estimate.pitch_rate as f32,
            gas_volume: o.estimate.gas_volume as f32,
            fill_valve: frac(self.command.fill, self.cfg.fill_max),
            dump_valve: frac(self.command.dump, self.cfg.dump_max),
            sliding: o.sigma as f32,
            alarms,
            phase,
        })
    }

    pub(super) fn send_mav_heartbeat(&mut self) {
        use salvage::MavState::*;
        let status = if self.stopping {
            MAV_STATE_POWEROFF
        } else if self.abort_dump.is_some() {
            MAV_STATE_EMERGENCY
        } else if self.alarms.sensor_stale || self.alarms.supply_low {
            MAV_STATE_CRITICAL
        } else if self.latest.seen_reading {
            MAV_STATE_ACTIVE
        } else {
            MAV_STATE_STANDBY
        };
        let m = salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
            custom_mode: self.last_output.phase as u32,
            mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
            autopilot: salvage::MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode: salvage::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: status,
            mavlink_version: 3,
        });
        self.send_mav(&m);
    }

    pub(super) fn send_text(&mut self, severity: salvage::MavSeverity, text: &str) {
        let m = salvage::MavMessage::STATUSTEXT(salvage::STATUSTEXT_DATA {
            severity,
            text: telemetry::status_text(text).into(),
            id: 0,
            chunk_seq: 0,
        });
        self.stats.status_texts += 1;
        self.send_mav(&m);
    }

    pub(super) fn header(&mut self) -> Header {
        let seq = self.mav_seq;
        self.mav_seq = self.mav_seq.wrapping_add(1);
        Header {
            seq,
            sysid: self.cfg.mavlink.sysid,
            compid: self.cfg.mavlink.compid,
        }
    }

    pub(super) fn send_mav(&mut self, m: &salvage::MavMessage) {
        let header = self.header();
        if let Some(frame) = telemetry::encode(header, m) {
            self.queue_mav(frame);
        }
    }

    pub(super) fn queue_mav(&mut self, frame: RawFrame) {
        let frame = match &mut self.signer {
            Some(signer) => {
                let us = self.cfg.mavlink.unix_boot_us + self.mav_clock.as_nanos() / 1000;
                match signer.sign(frame.as_frame(), Timestamp::from_unix_micros(us)) {
                    Ok(signed) => signed,
                    Err(_) => frame,
                }
            }
            None => frame,
        };
        self.stats.mavlink_frames_out += 1;
        self.stats.mavlink_bytes_out += frame.as_bytes().len() as u64;
        self.mav_out.push_back(frame);
    }

    pub(super) fn on_mavlink_frame(&mut self, now: SimTime, frame: FrameRef<'_>) {
        self.mav_clock = self.mav_clock.max(now);
        if let Some(v) = &mut self.verifier {
            // A signed link: only frames signed with the key, and not replayed, are acted on.
            let us = self.cfg.mavlink.unix_boot_us + self.mav_clock.as_nanos() / 1000;
            v.observe_time(Timestamp::from_unix_micros(us));
            let verdict = v.verify(frame);
            self.stats.mavlink_verify = v.counts();
            if verdict != Verdict::Accepted {
                return;
            }
        }
        if frame.msgid() != COMMAND_LONG {
            // Only COMMAND_LONG is for the board; heartbeats of the surface and the rest are
            // ignored.
            self.stats.mavlink_ignored += 1;
            return;
        }
        let from = frame.header();
        let raw = command_long_fields(frame.payload());
        if (raw.target_system != 0 && raw.target_system != self.cfg.mavlink.sysid)
            || (raw.target_component != 0 && raw.target_component != self.cfg.mavlink.compid)
        {
            self.stats.mavlink_ignored += 1;
            return;
        }
        self.stats.commands += 1;
        // A retransmission (confirmation > 0) of the command just executed, from the same
        // sender: its answer was lost on the way back. Answer again, do not act twice.
        if raw.confirmation > 0
            && let Some((sys, comp, last, result)) = self.last_command
            && (sys, comp) == (from.sysid, from.compid)
            && last.same_request(&raw)
        {
            self.stats.command_retransmissions += 1;
            self.send_ack(raw.command, result, from.sysid, from.compid);
            return;
        }
        let result = self.command_result(&raw);
        self.last_command = Some((from.sysid, from.compid, raw, result));
        self.push_event(BoardEvent::Command {
            command: raw.command,
            result,
        });
        self.send_ack(raw.command, result, from.sysid, from.compid);
        self.after_tick();
    }

    fn command_result(&mut self, c: &CommandLong) -> salvage::MavResult {
        use salvage::MavResult::*;
        let p = c.params;
        let positive = |v: f32| (v.is_finite() && v > 0.0).then_some(f64::from(v));
        let request = match c.command {
            mav::MAV_CMD_SALVAGE_START => Request::Start {
                target_depth: f64::from(p[0]),
                initial_flow: positive(p[1]),
            },
            mav::MAV_CMD_SALVAGE_SET_TARGET_DEPTH => Request::SetTargetDepth {
                depth: f64::from(p[0]),
                speed: positive(p[1]),
            },
            mav::MAV_CMD_SALVAGE_HOLD => Request::Hold,
            mav::MAV_CMD_SALVAGE_ABORT => {
                let dump = p[0];
                if !(dump.is_finite() && (0.0..=1.0).contains(&dump)) {
                    return MAV_RESULT_DENIED;
                }
                let frac = if dump == 0.0 { 1.0 } else { f64::from(dump) };
                let d = frac * self.cfg.dump_max;
                self.abort_dump = Some(d);
                self.command = ValveCommand { fill: 0.0, dump: d };
                self.send_text(
                    salvage::MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("abort: fill shut, dumping {:.0} %", frac * 100.0),
                );
                return MAV_RESULT_ACCEPTED;
            }
            _ => return MAV_RESULT_UNSUPPORTED,
        };
        if self.abort_dump.is_some() {
            return MAV_RESULT_DENIED;
        }
        match self.ctrl.request(self.control_now, &request) {
            RequestOutcome::Accepted => MAV_RESULT_ACCEPTED,
            RequestOutcome::TemporarilyRejected(why) => {
                self.send_text(
                    salvage::MavSeverity::MAV_SEVERITY_INFO,
                    &format!("command {}: {why}", c.command),
                );
                MAV_RESULT_TEMPORARILY_REJECTED
            }
            RequestOutcome::Denied(why) => {
                self.send_text(
                    salvage::MavSeverity::MAV_SEVERITY_INFO,
                    &format!("command {}: {why}", c.command),
                );
                MAV_RESULT_DENIED
            }
            RequestOutcome::Unsupported => MAV_RESULT_UNSUPPORTED,
        }
    }

    fn send_ack(&mut self, command: u16, result: salvage::MavResult, sysid: u8, compid: u8) {
        // Built from raw fields, so a command no dialect knows still gets its answer.
        let mut payload = [0u8; 10];
        payload[..2].copy_from_slice(&command.to_le_bytes());
        payload[2] = result as u8;
        payload[8] = sysid;
        payload[9] = compid;
        let len = payload.iter().rposition(|&b| b != 0).map_or(1, |i| i + 1);
        let header = self.header();
        // The dialects know COMMAND_ACK; without its CRC extra no frame could be checked.
        let Some(known) = mav::known::lookup(COMMAND_ACK) else {
            return;
        };
        if let Ok(frame) = RawFrame::build(
            mav::Version::V2,
            header,
            COMMAND_ACK,
            &payload[..len],
            known.crc_extra,
        ) {
            self.stats.acks += 1;
            self.queue_mav(frame);
        }
    }
}

/// The fields of a `COMMAND_LONG` payload (id 76), read raw so that any command number is
/// seen; MAVLink 2's truncated trailing zeros are restored.
#[derive(Debug, Clone, Copy)]
pub(super) struct CommandLong {
    params: [f32; 7],
    command: u16,
    target_system: u8,
    target_component: u8,
    confirmation: u8,
}

impl CommandLong {
    /// The same command with the same parameters (bit for bit; the confirmation aside).
    fn same_request(&self, other: &CommandLong) -> bool {
        self.command == other.command
            && (self.target_system, self.target_component)
                == (other.target_system, other.target_component)
            && self
                .params
                .iter()
                .zip(&other.params)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

fn command_long_fields(payload: &[u8]) -> CommandLong {
    let mut p = [0u8; 33];
    let n = payload.len().min(33);
    p[..n].copy_from_slice(&payload[..n]);
    let mut params = [0f32; 7];
    for (i, v) in params.iter_mut().enumerate() {
        *v = f32::from_le_bytes([p[4 * i], p[4 * i + 1], p[4 * i + 2], p[4 * i + 3]]);
    }
    CommandLong {
        params,
        command: u16::from_le_bytes([p[28], p[29]]),
        target_system: p[30],
        target_component: p[31],
        confirmation: p[32],
    }
}
