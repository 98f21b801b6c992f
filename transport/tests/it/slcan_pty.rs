//! slcan over a real pty pair: our host side on the far end, our adapter emulation on the
//! master; a lost port; reconnecting; and SocketCAN failing clearly on a kernel without CAN.

use std::sync::Arc;
use std::time::Duration;
use tokio::time::timeout;
use transport::slcan::AdapterState;
use transport::{
    Backoff, CanAddress, CanBus, CanFrame, CanId, CanInterface, Pty, Reconnecting, SlcanAdapter,
    TransportError,
};

const T: Duration = Duration::from_secs(5);

fn frames() -> Vec<CanFrame> {
    vec![
        CanFrame::new_data(CanId::standard(0x123).unwrap(), &[0xDE, 0xAD]).unwrap(),
        CanFrame::new_data(
            CanId::extended(0x1FFF_FFFF).unwrap(),
            &[1, 2, 3, 4, 5, 6, 7, 8],
        )
        .unwrap(),
        CanFrame::new_data(CanId::standard(0).unwrap(), &[]).unwrap(),
        CanFrame::new_remote(CanId::extended(0x18DA_F110).unwrap(), 3).unwrap(),
    ]
}

async fn wait_open<IO>(adapter: &SlcanAdapter<IO>)
where
    IO: tokio::io::AsyncRead + tokio::io::AsyncWrite + Send + 'static,
{
    timeout(T, async {
        while !adapter.state().open {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .expect("the host opened the channel");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn host_and_adapter_exchange_frames_over_a_pty() {
    timeout(Duration::from_secs(10), async {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyCANable");
        let pty = Pty::open_linked(&link).unwrap();
        let adapter = Arc::new(SlcanAdapter::new(pty, "emulated CANable"));

        // The adapter answers commands only while someone receives: collect what the host sends.
        let (tx, mut from_host) = tokio::sync::mpsc::unbounded_channel();
        let rx_task = {
            let adapter = adapter.clone();
            tokio::spawn(async move {
                loop {
                    match adapter.recv().await {
                        Ok(f) => tx.send(f).unwrap(),
                        Err(e) => return e,
                    }
                }
            })
        };

        let address = format!("slcan:{}@115200?bitrate=250000", link.display());
        let CanBus::Slcan(host) = CanBus::open(&address).await.unwrap() else {
            panic!("slcan backend")
        };
        wait_open(&adapter).await;
        assert_eq!(
            adapter.state(),
            AdapterState {
                open: true,
                listen_only: false,
                bitrate: Some(protocols::slcan::Bitrate::S5),
                timestamps: false,
            }
        );

        for f in frames() {
            host.send(&f).await.unwrap();
        }
        for f in frames() {
            assert_eq!(timeout(T, from_host.recv()).await.unwrap(), Some(f));
        }
        for f in frames().iter().rev() {
            adapter.send(f).await.unwrap();
        }
        for f in frames().iter().rev() {
            assert_eq!(timeout(T, host.recv()).await.unwrap().unwrap(), *f);
        }
        let s = adapter.stats();
        assert_eq!(
            (s.from_host, s.to_host, s.dropped_closed, s.refused),
            (4, 4, 0, 0)
        );
        assert_eq!(host.adapter_errors(), 0);
        assert_eq!(host.decoder_stats().await.dropped(), 0);

        // Unplug: the adapter goes away; the host learns that its port is lost.
        rx_task.abort();
        let _ = rx_task.await;
        drop(adapter);
        let e = timeout(T, host.recv())
            .await
            .expect("loss noticed")
            .unwrap_err();
        assert!(matches!(e, TransportError::PortLost { .. }), "{e}");
        assert!(e.is_link_lost());
        assert!(e.to_string().contains("ttyCANable"), "{e}");
        assert!(!link.exists(), "the link went with the pty");
    })
    .await
    .expect("test finished in time");
}

/// An emulated adapter on a fresh pty at `link`, serving commands in the background.
fn plug_in(link: &std::path::Path) -> (Arc<SlcanAdapter<Pty>>, tokio::task::JoinHandle<()>) {
    let adapter = Arc::new(SlcanAdapter::new(
        Pty::open_linked(link).unwrap(),
        "adapter",
    ));
    let task = {
        let adapter = adapter.clone();
        tokio::spawn(async move { while adapter.recv().await.is_ok() {} })
    };
    (adapter, task)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnecting_bus_reopens_a_replugged_port() {
    timeout(Duration::from_secs(10), async {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyACM0");
        let address: CanAddress = format!("slcan:{}", link.display()).parse().unwrap();
        let bus = Arc::new(Reconnecting::new(
            address,
            Backoff {
                initial: Duration::from_millis(10),
                max: Duration::from_millis(100),
            },
        ));
        let f1 = CanFrame::new_data(CanId::standard(1).unwrap(), &[1]).unwrap();
        let f2 = CanFrame::new_data(CanId::standard(2).unwrap(), &[2]).unwrap();

        // Not plugged in yet: the first open waits and retries.
        let waiting = {
            let bus = bus.clone();
            tokio::spawn(async move { bus.recv().await })
        };
        tokio::time::sleep(Duration::from_millis(50)).await;
        let (adapter, task) = plug_in(&link);
        wait_open(&adapter).await;
        adapter.send(&f1).await.unwrap();
        assert_eq!(timeout(T, waiting).await.unwrap().unwrap().unwrap(), f1);
        assert_eq!(bus.opens(), 1);

        // Unplug, and plug a new adapter in under the same name.
        task.abort();
        let _ = task.await;
        drop(adapter);
        let waiting = {
            let bus = bus.clone();
            tokio::spawn(async move { bus.recv().await })
        };
        tokio::time::sleep(Duration::from_millis(50)).await;
        let (adapter, _task) = plug_in(&link);
        wait_open(&adapter).await;
        adapter.send(&f2).await.unwrap();
        assert_eq!(timeout(T, waiting).await.unwrap().unwrap().unwrap(), f2);
        assert_eq!(bus.opens(), 2);
        bus.send(&f1).await.unwrap();
        timeout(T, async {
            while adapter.stats().from_host == 0 {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        })
        .await
        .unwrap();
    })
    .await
    .expect("test finished in time");
}

#[tokio::test]
async fn socketcan_open_fails_with_the_interface_and_errno() {
    // No such interface anywhere (on a kernel with CAN too): ENODEV; on a kernel without CAN
    // the socket itself may be refused: EAFNOSUPPORT.
    let e = CanBus::open("socketcan:nocan7").await.unwrap_err();
    let TransportError::SocketCanOpen { interface, .. } = &e else {
        panic!("{e}")
    };
    assert_eq!(interface, "nocan7");
    let errno = e.errno().unwrap();
    assert!(errno == 19 || errno == 97, "{e}");
    let text = e.to_string();
    assert!(
        text.contains("nocan7") && text.contains(&format!("errno {errno}")),
        "{text}"
    );
}

#[tokio::test]
async fn a_missing_serial_port_is_a_typed_open_error() {
    let e = CanBus::open("slcan:/dev/does-not-exist@115200")
        .await
        .unwrap_err();
    assert!(
        matches!(&e, TransportError::SerialOpen { path, .. } if path == "/dev/does-not-exist"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emulated_adapter_bridged_onto_the_virtual_bus() {
    timeout(Duration::from_secs(10), async {
        let hub = transport::VirtualBus::start("127.0.0.1:0").await.unwrap();
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyVCAN0");
        let adapter = SlcanAdapter::new(Pty::open_linked(&link).unwrap(), "adapter");
        let member = hub.join("vcan0", false).unwrap();
        let bridged = tokio::spawn(async move { transport::bridge(&adapter, &member).await });

        let tcp = CanBus::open(&hub.address("vcan0")).await.unwrap();
        let serial = CanBus::open(&format!("slcan:{}", link.display()))
            .await
            .unwrap();
        let [a, b, ..] = frames()[..] else { panic!() };
        // The host's first frame also proves its init went through the adapter.
        serial.send(&a).await.unwrap();
        assert_eq!(timeout(T, tcp.recv()).await.unwrap().unwrap(), a);
        tcp.send(&b).await.unwrap();
        assert_eq!(timeout(T, serial.recv()).await.unwrap().unwrap(), b);
        bridged.abort();
    })
    .await
    .expect("test finished in time");
}
