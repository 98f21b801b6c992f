//! NMEA source timestamps: a sentence's own UTC, else the receive time.

use super::*;

/// `body` (`GPZDA,...`) as a sentence line with its checksum.
fn nmea_line(body: &str) -> String {
    format!(
        "${body}*{:02X}\r\n",
        protocols::nmea::checksum(body.as_bytes())
    )
}

/// NMEA lines written on a pty: sentences with a UTC time field are stamped with it (RMC and
/// ZDA with their own date, GGA with the last date known, across midnight), others and a GGA
/// before any date with the receive time. Checked on Zenoh (the time attachment and the
/// sample timestamp) and in the MCAP (publish time = the stamp, log time = receive time).
/// The expected times are Unix seconds from `date -u -d 2026-07-04T20:15:30Z +%s` and
/// `... 23:59:59Z`, not from the gateway's arithmetic.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn nmea_sentences_carry_their_own_utc_else_the_receive_time() {
    const S: u64 = 1_000_000_000;
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let _radio = transport::Pty::open_linked(&link).unwrap();
    let gps = dir.path().join("gps");
    let mut pty = transport::Pty::open_linked(&gps).unwrap();
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "nmea_raw/gps");
    let (rmc, _m) = collect(&session, "nmea/GP/RMC");
    let logs = dir.path().join("logs");
    let extra = format!(
        "[[input.nmea_serial]]\nname = \"gps\"\npath = \"{}\"\n{}",
        gps.display(),
        mcap(&logs)
    );
    let gw = Gateway::start(&config("nmea", &link, port, "", &extra));
    wait_alive(&session, "nmea").await;

    let gga = |t: &str| format!("GPGGA,{t},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
    // (sentence body, expected source time in ns; None: the receive time)
    let cases: Vec<(String, Option<u64>)> = vec![
        (gga("120000.00"), None),
        (
            "GPZDA,201530.00,04,07,2026,00,00".into(),
            Some(1_783_196_130 * S),
        ),
        (gga("201531.50"), Some(1_783_196_131 * S + S / 2)),
        ("YXXDR,P,101325,P,HULL".into(), None),
        (
            "GPRMC,235959.00,A,4807.038,N,01131.000,E,022.4,084.4,040726,003.1,W".into(),
            Some(1_783_209_599 * S),
        ),
        (gga("000001.00"), Some(1_783_209_601 * S)),
    ];
    // Wait for the port to be open: the first line must not be lost to a closed port.
    let (status, _s) = collect(&session, "gateway/nmea/status");
    wait_until(30, "the NMEA port open", || {
        last_status(&status).is_some_and(|s| s["links"]["gps"]["open"] == true)
    })
    .await;
    for (k, (body, _)) in cases.iter().enumerate() {
        pty.write_all(nmea_line(body).as_bytes()).await.unwrap();
        wait_until(30, "the sentence on zenoh", || raw.len() > k).await;
    }
    let samples = raw.samples();
    assert_eq!(samples.len(), cases.len());
    for (s, (body, want)) in samples.iter().zip(&cases) {
        let text = String::from_utf8(s.payload().to_bytes().into_owned()).unwrap();
        assert!(text.starts_with(&format!("${body}*")), "{text}");
        let att: serde_json::Value =
            serde_json::from_slice(&s.attachment().unwrap().to_bytes()).unwrap();
        let t = att["t_ns"].as_u64().unwrap();
        let rx = att["rx_ns"].as_u64().unwrap();
        match want {
            Some(w) => {
                assert_eq!(att["clock"], "source", "{body}: {att}");
                assert_eq!(t, *w, "{body}");
            }
            None => {
                assert_eq!(att["clock"], "receive", "{body}: {att}");
                assert_eq!(t, rx, "{body}");
            }
        }
        let ts = s.timestamp().unwrap().get_time().to_duration().as_nanos() as u64;
        assert!(ts.abs_diff(t) < 1000, "{body}: timestamp {ts} vs {t}");
    }
    assert_eq!(rmc.len(), 1);
    let att: serde_json::Value =
        serde_json::from_slice(&rmc.samples()[0].attachment().unwrap().to_bytes()).unwrap();
    assert_eq!(att["t_ns"].as_u64(), Some(1_783_209_599 * S));
    gw.stop().await;

    let files = mcap_files(&logs);
    let msgs: Vec<logbook::LoggedMessage> = files
        .iter()
        .flat_map(|p| logbook::LogFile::open(p).unwrap().messages().unwrap())
        .filter(|m| m.topic == "/nmea/gps")
        .collect();
    assert_eq!(msgs.len(), cases.len());
    for (m, (body, want)) in msgs.iter().zip(&cases) {
        match want {
            Some(w) => assert_eq!(m.publish_time, *w, "{body}"),
            None => assert_eq!(m.publish_time, m.log_time, "{body}"),
        }
    }
}
