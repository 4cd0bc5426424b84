//! # fault-lab
//!
//! A 3D discrete-element model of a sheared granular fault (Giacco, de Arcangelis, Pica
//! Ciamarra, Lippiello, "Synchronized oscillations and acoustic fluidization in confined
//! granular materials"): spheres between two rough rigid plates, the top plate pressed by a
//! constant pressure and dragged by a spring pulled at constant speed.
//!
//! Units: mass in grain mass m, length in grain diameter d, time in sqrt(m/k_m).
//!
//! The crate is built in layers; each may use only those below it (a test,
//! `layers::lower_layers_never_name_higher_ones`, holds every file to this):
//!
//! | layer | owns | may use |
//! |---|---|---|
//! | [`engine`] | `state/`: configuration, particles, plates, world, preparation; `step/`: contact law, neighbours, force pass, grain phases, shares, stepper; `io/`: state files, LAMMPS import/export, shipped presets | std, serde, nalgebra, flate2 (threads: its own helper, no pool); utoipa's derive (a type's JSON shape, beside serde's) |
//! | [`measure`] | what is measured on a stepping world or a copy: plate samples and statistics, slips, classes, P(θ) and σ, spectra, windows, D²_min, the resonance scan; `acoustics/`: the ring-down and its damped-sinusoid fit, the normal modes (their linear algebra in `modes_la`), the seismogram, spectrogram and song figures, the song along the stick-slip cycle conditioned on slips (`cycle`); every CSV writer | `engine`; rustfft, nalgebra, faer; utoipa's derive |
//! | [`lab`] | the worker that owns the live world, the HTTP/WebSocket server, the Rerun recorder | `engine`, `measure`; tokio, axum, tower-http, rerun, utoipa |
//! | [`studies`] | headless runs, the paper's reproduction, parameter studies and scans, the song along the cycle, figures | `engine`, `measure`; plotters, indicatif |
//! | [`cli`] | the command line: `cli/mod.rs` the commands and the argument groups they share, one file per command or family | everything |
//!
//! Analysis runs on copies (replicas, recorded series), never on the live world.

pub mod cli;
pub mod engine;
pub mod lab;
pub mod measure;
pub mod studies;

pub use engine::state::config::Config;
pub use engine::World;

#[cfg(test)]
mod layers {
    //! The layer rule of the crate doc, checked on the source text.

    use std::path::Path;

    /// (folder, the crate's modules it must not name, external crates it must not use)
    const RULES: [(&str, &[&str], &[&str]); 4] = [
        (
            "engine",
            &["measure", "lab", "studies", "cli"],
            &[
                "tokio",
                "axum",
                "tower",
                "tower_http",
                "rerun",
                "plotters",
                "indicatif",
                "rustfft",
                "rayon",
                "faer",
            ],
        ),
        (
            "measure",
            &["lab", "studies", "cli"],
            &[
                "tokio",
                "axum",
                "tower",
                "tower_http",
                "rerun",
                "plotters",
                "indicatif",
            ],
        ),
        ("lab", &["studies", "cli"], &["plotters", "indicatif"]),
        (
            "studies",
            &["lab", "cli"],
            &["tokio", "axum", "tower", "tower_http", "rerun"],
        ),
    ];

    fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                rust_files(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }

    /// The code of a file: its lines less the comments (which may speak of anything).
    fn code_of(text: &str) -> String {
        text.lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Whether `text` names `path` as a path root (`name::…` not preceded by a letter, a
    /// digit, `_` or `:` — so `crate::lab::` and `lab::` count, `collab::` does not).
    fn names(text: &str, root: &str) -> bool {
        let pat = format!("{root}::");
        text.match_indices(&pat).any(|(i, _)| {
            let before = text[..i].chars().next_back();
            let crate_path = text[..i].ends_with("crate::");
            crate_path || !before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':')
        })
    }

    #[test]
    fn lower_layers_never_name_higher_ones() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut checked = 0;
        for (layer, modules, crates) in RULES {
            let mut files = Vec::new();
            rust_files(&src.join(layer), &mut files);
            assert!(!files.is_empty(), "no files in src/{layer}");
            for f in files {
                let text = std::fs::read_to_string(&f).unwrap();
                // comments may speak of other layers; code may not
                let code = code_of(&text);
                for m in modules {
                    assert!(
                        !code.contains(&format!("crate::{m}::"))
                            && !code.contains(&format!("crate::{m};"))
                            && !code.contains(&format!("crate::{m}}}")),
                        "{} (layer {layer}) names the higher module {m}",
                        f.display()
                    );
                }
                for c in crates {
                    assert!(
                        !names(&code, c) && !code.contains(&format!("extern crate {c}")),
                        "{} (layer {layer}) uses the crate {c}",
                        f.display()
                    );
                }
                checked += 1;
            }
        }
        assert!(checked > 30, "only {checked} files checked");
    }

    /// A file's module path from its place under `src/` (`lab/server/mod.rs` → `lab::server`).
    fn module_of(src: &Path, file: &Path) -> String {
        let rel = file.strip_prefix(src).unwrap().with_extension("");
        let mut parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        if parts.last().is_some_and(|p| p == "mod") {
            parts.pop();
        }
        parts.join("::")
    }

    /// The modules of `known` that `code` (the file of module `me`) names: `crate::a::b` paths
    /// and `super::x` paths resolved against `me`. A name counts for the longest module it
    /// spells (`crate::lab::server::ws::` names `lab::server::ws`, not `lab::server`).
    fn named_modules(code: &str, me: &str, known: &[String]) -> Vec<String> {
        // the module `super::` stands for in this file: the parent of its module, whether
        // the file is a folder's `mod.rs` or a file of its own
        let mut parent: Vec<&str> = me.split("::").collect();
        parent.pop();
        let parent = parent.join("::");
        let mut out = Vec::new();
        for (prefix, base) in [("crate::", String::new()), ("super::", parent)] {
            for (i, _) in code.match_indices(prefix) {
                if code[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_' || c == ':') {
                    continue;
                }
                let rest = &code[i + prefix.len()..];
                let path: String = rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                    .collect();
                let mut full = if base.is_empty() {
                    path.clone()
                } else {
                    format!("{base}::{path}")
                };
                // the longest known module this path starts with
                loop {
                    let trimmed = full.trim_end_matches(':').to_string();
                    if known.contains(&trimmed) {
                        if trimmed != me && !out.contains(&trimmed) {
                            out.push(trimmed);
                        }
                        break;
                    }
                    match trimmed.rfind("::") {
                        Some(k) => full = trimmed[..k].to_string(),
                        None => break,
                    }
                }
            }
        }
        out
    }

    /// Whether one of `a`, `b` is the other or contains it (a folder's opening file and the
    /// files of that folder are one module tree: the parent declares its children, a child
    /// may use what its parent shares).
    fn nested(a: &str, b: &str) -> bool {
        a == b || a.starts_with(&format!("{b}::")) || b.starts_with(&format!("{a}::"))
    }

    /// A circle in the graph of "file names module", edges between nested modules left out:
    /// the modules along it, first repeated at the end, if there is one.
    fn find_circle(edges: &[(String, Vec<String>)]) -> Option<Vec<String>> {
        fn visit(
            at: &str,
            edges: &[(String, Vec<String>)],
            state: &mut std::collections::HashMap<String, u8>,
            stack: &mut Vec<String>,
        ) -> Option<Vec<String>> {
            state.insert(at.to_string(), 1);
            stack.push(at.to_string());
            let next = edges.iter().find(|(m, _)| m == at).map(|(_, n)| n.clone());
            for n in next.unwrap_or_default() {
                if nested(at, &n) {
                    continue;
                }
                match state.get(&n).copied() {
                    Some(1) => {
                        let k = stack.iter().position(|s| *s == n).unwrap();
                        let mut c = stack[k..].to_vec();
                        c.push(n);
                        return Some(c);
                    }
                    Some(_) => {}
                    None => {
                        if let Some(c) = visit(&n, edges, state, stack) {
                            return Some(c);
                        }
                    }
                }
            }
            stack.pop();
            state.insert(at.to_string(), 2);
            None
        }
        let mut state = std::collections::HashMap::new();
        for (m, _) in edges {
            if !state.contains_key(m) {
                if let Some(c) = visit(m, edges, &mut state, &mut Vec::new()) {
                    return Some(c);
                }
            }
        }
        None
    }

    /// Within a layer the files point one way too: no circle of files naming each other
    /// (a module and the modules inside it excepted, and test modules, which may use both
    /// ends of a round trip).
    #[test]
    fn no_circle_between_the_files_of_a_layer() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        for layer in ["engine", "measure", "lab", "studies", "cli"] {
            let mut files = Vec::new();
            rust_files(&src.join(layer), &mut files);
            let known: Vec<String> = files.iter().map(|f| module_of(&src, f)).collect();
            let edges: Vec<(String, Vec<String>)> = files
                .iter()
                .map(|f| {
                    let me = module_of(&src, f);
                    let text = std::fs::read_to_string(f).unwrap();
                    // a file's test module may use any file of its layer (a round trip
                    // needs both ends): the arrows are those of the code before it
                    let before_tests = text.split("#[cfg(test)]").next().unwrap_or("");
                    let code = code_of(before_tests);
                    let named = named_modules(&code, &me, &known);
                    (me, named)
                })
                .collect();
            if let Some(c) = find_circle(&edges) {
                panic!("a circle in layer {layer}: {}", c.join(" → "));
            }
        }
    }

    /// The circle check finds a circle of two files and of three, resolves `super::`, and lets
    /// a folder's opening file and its files name each other.
    #[test]
    fn the_circle_check_catches_a_circle() {
        let known: Vec<String> = [
            "lab",
            "lab::api",
            "lab::scan",
            "lab::server",
            "lab::server::ws",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let api = named_modules("use crate::lab::scan::ScanStatus;", "lab::api", &known);
        assert_eq!(api, vec!["lab::scan".to_string()]);
        let scan = named_modules("use super::api::CommandError;", "lab::scan", &known);
        assert_eq!(scan, vec!["lab::api".to_string()]);
        let ws = named_modules(
            "use super::AppState; crate::lab::server::ws::f",
            "lab::server::ws",
            &known,
        );
        assert_eq!(ws, vec!["lab::server".to_string()]);
        let e = |v: &[(&str, &[&str])]| -> Vec<(String, Vec<String>)> {
            v.iter()
                .map(|(m, n)| (m.to_string(), n.iter().map(|s| s.to_string()).collect()))
                .collect()
        };
        assert!(find_circle(&e(&[
            ("lab::api", &["lab::scan"]),
            ("lab::scan", &["lab::api"])
        ]))
        .is_some());
        assert!(find_circle(&e(&[
            ("a::x", &["a::y"]),
            ("a::y", &["a::z"]),
            ("a::z", &["a::x"])
        ]))
        .is_some());
        assert!(find_circle(&e(&[
            ("a::x", &["a::y"]),
            ("a::y", &["a::z"]),
            ("a::z", &[])
        ]))
        .is_none());
        // parent and child name each other: one module tree, not a circle
        assert!(find_circle(&e(&[
            ("lab::server", &["lab::server::ws"]),
            ("lab::server::ws", &["lab::server"])
        ]))
        .is_none());
    }

    /// The check itself catches what it must: a lower file naming a higher module or crate.
    #[test]
    fn the_layer_check_catches_a_violation() {
        assert!(names("use tokio::sync;", "tokio"));
        assert!(names("x = crate::lab::worker::f();", "lab"));
        assert!(!names("let collab::x = 1;", "lab"));
        assert!(!names("rerun_like::x", "rerun"));
    }
}
