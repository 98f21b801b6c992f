//! Code generated at build time, from the two catalogues this crate encodes:
//! - `build/dbc.rs`: the typed CAN messages of `can/salvage.dbc`;
//! - `build/mavlink.rs`: the salvage MAVLink dialect `mavlink/salvage.xml` with mavlink-bindgen.

#[path = "build/dbc.rs"]
mod dbc;
#[path = "build/mavlink.rs"]
mod mavlink;

fn main() {
    println!("cargo::rerun-if-changed=build");
    dbc::main();
    mavlink::main();
}
