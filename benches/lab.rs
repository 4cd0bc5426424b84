//! Lab throughput benchmark (not a test): simulation speed of the worker with 0 and with 20
//! WebSocket clients connected, with 50 and one stalled, and with the Rerun recording off and
//! on, measured back to back in one process. Run with `cargo bench --bench lab` (about two
//! minutes).
//!
//! Prints particle-steps per second for each case and the ratios to the quiet case, then the
//! resident memory of a `fault-lab serve --running` process with 50 WebSocket clients (25
//! reading, 25 stalled: connected, never reading).

#[path = "../tests/common/child.rs"]
mod child;

use fault_lab::lab::worker::{self, Command, Reply, WorkerOptions};
use futures_util::StreamExt;
use std::time::{Duration, Instant};

async fn measure(clients: usize, stalled: usize, record: bool, seconds: f64) -> f64 {
    let world = fault_lab::engine::io::shipped::default_world().expect("shipped state");
    let spheres = world.particles().len() as f64;
    let dir = std::env::temp_dir().join(format!("fault-lab-bench-{}", std::process::id()));
    let recorder = record.then(|| {
        fault_lab::lab::recorder::Recorder::create(&dir.join("bench.rrd")).expect("recorder")
    });
    let (handle, join) = worker::spawn(
        world,
        WorkerOptions {
            threads: 1,
            start_running: false,
            recorder,
            preset: None,
        },
    )
    .unwrap();
    let (addr, stop) = fault_lab::lab::server::serve_on_free_port(
        handle.clone(),
        fault_lab::lab::server::default_static_dir(),
    )
    .await
    .unwrap();
    let mut readers = Vec::new();
    for _ in 0..clients {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws"))
            .await
            .unwrap();
        readers.push(tokio::spawn(async move {
            let mut ws = ws;
            let mut bytes = 0usize;
            while let Some(Ok(m)) = ws.next().await {
                bytes += m.len();
            }
            bytes
        }));
    }
    // stalled clients: connected, never reading
    let mut held = Vec::new();
    for _ in 0..stalled {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws"))
            .await
            .unwrap();
        held.push(ws);
    }
    let step_of = |r: Reply| match r {
        Reply::State(s) => s.step,
        _ => 0,
    };
    handle.ask(Command::Start).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s0 = step_of(handle.ask(Command::State).await.unwrap());
    let t0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let s1 = step_of(handle.ask(Command::State).await.unwrap());
    let el = t0.elapsed().as_secs_f64();
    let _ = stop.send(true);
    drop(held);
    handle.ask(Command::Shutdown).await.ok();
    tokio::task::spawn_blocking(move || join.join()).await.ok();
    let mut received = 0;
    for r in readers {
        received += r.await.unwrap_or(0);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let rate = (s1 - s0) as f64 * spheres / el;
    println!(
        "clients={clients:2} stalled={stalled} record={record:5}: {:.3e} particle-steps/s ({:.0} steps/s), clients received {:.1} MB",
        rate,
        (s1 - s0) as f64 / el,
        received as f64 / 1e6
    );
    rate
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let secs = 10.0;
        let quiet = measure(0, 0, false, secs).await;
        let crowd = measure(20, 0, false, secs).await;
        let rec = measure(0, 0, true, secs).await;
        let both = measure(20, 0, true, secs).await;
        let class = measure(50, 1, false, secs).await;
        println!("ratio_20_clients={:.3}", crowd / quiet);
        println!("ratio_50_clients_1_stalled={:.3}", class / quiet);
        println!("ratio_recording={:.3}", rec / quiet);
        println!("ratio_20_clients_recording={:.3}", both / quiet);
        rss_under_clients(50).await;
    });
}

async fn rss_under_clients(clients: usize) {
    let (mut server, base) = child::spawn_server(&["--running"]);
    let addr = base.trim_start_matches("http://").to_string();
    let (idle, _) = child::rss_mb(server.id());
    let mut held = Vec::new();
    for k in 0..clients {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws"))
            .await
            .unwrap();
        if k % 2 == 0 {
            held.push(tokio::spawn(async move {
                let mut ws = ws;
                while let Some(Ok(_)) = ws.next().await {}
            }));
        } else {
            // stalled: kept open, never read
            held.push(tokio::spawn(async move {
                let _ws = ws;
                tokio::time::sleep(Duration::from_secs(3600)).await;
            }));
        }
    }
    tokio::time::sleep(Duration::from_secs(15)).await;
    let (now, peak) = child::rss_mb(server.id());
    println!("rss_{clients}_clients: idle {idle:.0} MB, after 15 s {now:.0} MB, peak {peak:.0} MB");
    for h in held {
        h.abort();
    }
    let _ = server.kill();
    let _ = server.wait();
}
