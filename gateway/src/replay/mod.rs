//! Replaying field logs. So far the core: [`engine`], the sans-IO state machine that says when
//! each message is due (absolute schedule, rate, pause, seek, step, loop) and keeps the
//! lateness. The drivers (`gateway replay --to zenoh|can|mavlink`) are still to come.

pub mod engine;
