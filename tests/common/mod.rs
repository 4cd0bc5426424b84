//! Helpers shared by the integration tests: small hand-built worlds.
#![allow(dead_code)]

pub mod child;
pub mod lab;
pub mod schema;

use fault_lab::engine::state::config::Config;
use fault_lab::engine::{GrainInit, Layout, Vec3, World};

/// True when a test's prerequisite is there. When it is missing: false, with a loud line,
/// if `FAULT_LAB_ALLOW_SKIP=1` is set (the README's opt-out for machines without Chromium,
/// LAMMPS); otherwise the test fails. CI never sets the opt-out.
pub fn prerequisite(what: &str, present: bool) -> bool {
    if present {
        return true;
    }
    if std::env::var("FAULT_LAB_ALLOW_SKIP").as_deref() == Ok("1") {
        eprintln!("!!! SKIPPED (FAULT_LAB_ALLOW_SKIP=1): {what} !!!");
        return false;
    }
    panic!("{what}; install it (.ci/run does) or set FAULT_LAB_ALLOW_SKIP=1 to skip");
}

/// A small fault prepared by `fault-lab prepare` in `dir` (its state file returned): 200
/// grains between plates of 6 × 6, the drive stopped. Measurements that take "the first stick
/// state" from it (the ring-down, the modes, the lab's mode) see the same contact network.
pub fn small_fault(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let state = dir.join("small.flstate");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_fault-lab"))
        .args(["prepare", "--seed", "3", "--out"])
        .arg(&state)
        .args([
            "--set",
            "system.n_grains=200",
            "--set",
            "system.lx=6",
            "--set",
            "system.ly=6",
            "--set",
            "system.plate_spheres=36",
            "--set",
            "preparation.drag_time=10",
            "--set",
            "preparation.settle_time=20",
            "--set",
            "preparation.preshear_time=10",
            "--set",
            "drive.velocity=0",
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    state
}

/// The official `rerun` CLI, if installed.
pub fn rerun_cli() -> Option<std::path::PathBuf> {
    let p = std::path::PathBuf::from(
        std::env::var("FAULT_LAB_RERUN")
            .unwrap_or_else(|_| "/var/tmp/fault-lab-rerun-venv/bin/rerun".into()),
    );
    let ok = std::process::Command::new(&p)
        .arg("--version")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("0.36.3"));
    ok.then_some(p)
}

/// `rerun` with its configuration in `dir` (analytics off, nothing written to $HOME).
pub fn rerun_cmd(cli: &std::path::Path, dir: &std::path::Path) -> std::process::Command {
    let with_env = |c: &mut std::process::Command| {
        c.env("XDG_CONFIG_HOME", dir.join("config"))
            .env("XDG_DATA_HOME", dir.join("data"));
    };
    if !dir.join("config").exists() {
        let mut off = std::process::Command::new(cli);
        with_env(&mut off);
        let _ = off.args(["analytics", "disable"]).output();
    }
    let mut c = std::process::Command::new(cli);
    with_env(&mut c);
    c
}

/// A study of 48 grains in a 4 × 4 box with a preparation of 10 time units (tasks of a
/// fraction of a second): `name`, `seeds`, then the rest of the file (grid, protocol).
pub fn tiny_study(name: &str, seeds: &str, rest: &str) -> String {
    format!(
        r#"name = "{name}"
seeds = {seeds}
[base]
"system.n_grains" = 48
"system.lx" = 4.0
"system.ly" = 4.0
"system.plate_spheres" = 16
"preparation.drag_time" = 4.0
"preparation.settle_time" = 3.0
"preparation.preshear_time" = 3.0
{rest}"#
    )
}

/// A task's `result.json` without its wall times (which differ between runs of one task).
pub fn physics_of(path: &std::path::Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("prepare_s");
    m.remove("measure_s");
    v
}

/// A configuration with the plates unloaded and undriven (p = 0, k = 0, V = 0).
pub fn free_config() -> Config {
    let mut c = Config::default();
    c.drive.pressure = 0.0;
    c.drive.spring_k = 0.0;
    c.drive.velocity = 0.0;
    c
}

/// Plates on a regular 20 × 5 grid at z = 0 (bottom) and z = `top_z` (top).
pub fn grid_plates(top_z: f64) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut bottom = Vec::new();
    let mut top = Vec::new();
    for i in 0..20 {
        for j in 0..5 {
            let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
            bottom.push(Vec3::new(x, y, 0.0));
            top.push(Vec3::new(x, y, top_z));
        }
    }
    (bottom, top)
}

/// A world with the given grains between grid plates far apart.
pub fn world_with(config: Config, grains: Vec<GrainInit>, top_z: f64) -> World {
    let (bottom, top) = grid_plates(top_z);
    World::new(config, Layout::new(grains, bottom, top)).expect("valid test world")
}

/// A grain of diameter 1 at `pos` moving with `vel`.
pub fn grain(pos: Vec3, vel: Vec3) -> GrainInit {
    GrainInit {
        pos,
        vel,
        omega: Vec3::zeros(),
        diameter: 1.0,
    }
}

/// `n` grains on a jittered lattice filling z in [z0, z1], with random velocities of scale
/// `v` (deterministic in `seed`).
pub fn gas(n: usize, z0: f64, z1: f64, v: f64, seed: u64) -> Vec<GrainInit> {
    let mut rng = fault_lab::engine::state::rng::Rng::new(seed);
    let mut out = Vec::new();
    let (nx, ny) = (16, 4);
    let layers = n.div_ceil(nx * ny);
    let dz = (z1 - z0) / layers.max(1) as f64;
    'a: for k in 0..layers {
        for j in 0..ny {
            for i in 0..nx {
                if out.len() == n {
                    break 'a;
                }
                let pos = Vec3::new(
                    (i as f64 + 0.5) * 20.0 / nx as f64 + rng.range(-0.1, 0.1),
                    (j as f64 + 0.5) * 5.0 / ny as f64 + rng.range(-0.1, 0.1),
                    z0 + (k as f64 + 0.5) * dz,
                );
                let vel = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * v;
                out.push(grain(pos, vel));
            }
        }
    }
    out
}

/// The reference LAMMPS start state kept in the repository (`tests/data/lammps`).
pub fn anchor_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/lammps")
}

/// Reading `.rrd` recordings back with the Rerun crate's own decoder.
pub mod rrd {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    use std::collections::BTreeMap;

    /// Each chunk of a recording, in its order, to `each`; the number of messages read (an
    /// undecodable message is the error).
    fn each_chunk(bytes: &[u8], mut each: impl FnMut(&Chunk)) -> Result<usize, String> {
        let mut msgs = 0;
        for msg in DecoderApp::decode_lazy(std::io::BufReader::new(bytes)) {
            let msg = msg.map_err(|e| e.to_string())?;
            msgs += 1;
            if let LogMsg::ArrowMsg(_, arrow) = msg {
                each(&Chunk::from_arrow_msg(&arrow).map_err(|e| e.to_string())?);
            }
        }
        Ok(msgs)
    }

    /// Each chunk of data over time of `entity`, in the recording's order, to `each`.
    fn each_temporal_chunk_of(
        bytes: &[u8],
        entity: &str,
        mut each: impl FnMut(&Chunk),
    ) -> Result<(), String> {
        each_chunk(bytes, |chunk| {
            if !chunk.is_static() && chunk.entity_path().to_string() == entity {
                each(chunk);
            }
        })
        .map(|_| ())
    }

    /// Rows of data over time per entity path of a recording (static rows — a series' style
    /// or name, fixed geometry — are not counted: an entity that has only them is 0).
    pub fn entity_rows(bytes: &[u8]) -> Result<BTreeMap<String, usize>, String> {
        let mut out = BTreeMap::new();
        let msgs = each_chunk(bytes, |chunk| {
            let rows = out.entry(chunk.entity_path().to_string()).or_insert(0);
            if !chunk.is_static() {
                *rows += chunk.num_rows();
            }
        })?;
        if msgs == 0 {
            return Err("no messages".into());
        }
        Ok(out)
    }

    /// Every entity with scalar rows over time, with its legend names (static `SeriesLines`
    /// names; empty: it has none).
    pub fn series_names(bytes: &[u8]) -> Result<BTreeMap<String, Vec<String>>, String> {
        let mut scalars = BTreeMap::new();
        let mut names: BTreeMap<String, Vec<String>> = BTreeMap::new();
        each_chunk(bytes, |chunk| {
            let entity = chunk.entity_path().to_string();
            if chunk.is_static() {
                for row in
                    chunk.iter_component::<rerun::components::Name>("SeriesLines:names".into())
                {
                    names
                        .entry(entity.clone())
                        .or_default()
                        .extend(row.iter().map(|n| n.as_str().to_owned()));
                }
            } else if chunk
                .components()
                .get_array("Scalars:scalars".into())
                .is_some()
            {
                scalars.insert(entity, Vec::new());
            }
        })?;
        for (entity, n) in &mut scalars {
            *n = names.remove(entity).unwrap_or_default();
        }
        Ok(scalars)
    }

    /// The values of the scalar series `entity` (e.g. `/plate/x`) over time, in the
    /// recording's order.
    pub fn scalar_values(bytes: &[u8], entity: &str) -> Result<Vec<f64>, String> {
        let mut out = Vec::new();
        each_temporal_chunk_of(bytes, entity, |chunk| {
            for row in chunk.iter_slices::<f64>("Scalars:scalars".into()) {
                out.extend_from_slice(row);
            }
        })?;
        Ok(out)
    }

    /// The values of each bar chart logged to `entity`, in the recording's order.
    pub fn bar_charts(bytes: &[u8], entity: &str) -> Result<Vec<Vec<f64>>, String> {
        let (mut out, mut odd) = (Vec::new(), None);
        each_temporal_chunk_of(bytes, entity, |chunk| {
            for row in
                chunk.iter_component::<rerun::components::TensorData>("BarChart:values".into())
            {
                for t in row.iter() {
                    match &t.0.buffer {
                        rerun::datatypes::TensorBuffer::F64(b) => out.push(b.to_vec()),
                        rerun::datatypes::TensorBuffer::F32(b) => {
                            out.push(b.iter().map(|&v| f64::from(v)).collect())
                        }
                        other => odd = Some(format!("bar chart of {other:?}")),
                    }
                }
            }
        })?;
        odd.map_or(Ok(out), Err)
    }

    /// Fails naming every scalar series of the recording without a legend name that states
    /// its unit (`[…]` at its end: the recording's convention, docs/api.md).
    pub fn assert_series_have_units(bytes: &[u8]) {
        let named = series_names(bytes).expect("recording decodes");
        assert!(!named.is_empty(), "no scalar series");
        let bad: Vec<_> = named
            .iter()
            .filter(|(_, n)| n.is_empty() || n.iter().any(|n| !n.trim_end().ends_with(']')))
            .collect();
        assert!(
            bad.is_empty(),
            "series without a unit in their name: {bad:?}"
        );
    }
}
