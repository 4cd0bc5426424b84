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
//! | [`engine`] | configuration, state, contact law, neighbours, stepping, preparation, state files, LAMMPS import/export, shipped presets | std, serde, nalgebra, flate2 (threads: its own helper, no pool) |
//! | [`measure`] | what is measured on a stepping world or a copy: plate samples and statistics, slips, classes, P(θ) and σ, spectra, windows, D²_min; every CSV writer | `engine`; rustfft |
//! | [`lab`] | the worker that owns the live world, the HTTP/WebSocket server, the Rerun recorder | `engine`, `measure`; tokio, axum, tower-http, rerun |
//! | [`studies`] | headless runs, the paper's reproduction, parameter studies and scans, figures | `engine`, `measure`; plotters, indicatif |
//! | [`cli`] | the command line | everything |
//!
//! Analysis runs on copies (replicas, recorded series), never on the live world.

pub mod cli;
pub mod engine;
pub mod lab;
pub mod measure;
pub mod studies;

pub use engine::config::Config;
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
                let code: String = text
                    .lines()
                    .filter(|l| !l.trim_start().starts_with("//"))
                    .collect::<Vec<_>>()
                    .join("\n");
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

    /// The check itself catches what it must: a lower file naming a higher module or crate.
    #[test]
    fn the_layer_check_catches_a_violation() {
        assert!(names("use tokio::sync;", "tokio"));
        assert!(names("x = crate::lab::worker::f();", "lab"));
        assert!(!names("let collab::x = 1;", "lab"));
        assert!(!names("rerun_like::x", "rerun"));
    }
}
