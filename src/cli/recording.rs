//! `fault-lab recording`: what a session recording (.rrd) holds: its checkpoints, whether
//! each is intact, and where decoding stopped.

use anyhow::{Context, Result};
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum RecordingCommand {
    /// The checkpoints of a recording (each a full state to resume from with
    /// `serve --from-recording FILE --at T`), and whether each is intact.
    Info {
        /// The recording.
        path: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

pub(super) fn recording_info(path: &std::path::Path, json: bool) -> Result<()> {
    use crate::lab::recording;
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot open recording {}", path.display()))?;
    let found = recording::scan(std::io::BufReader::new(file), |_, _| false)?;
    let (first, last) = (found.plate_span.map(|s| s.0), found.plate_span.map(|s| s.1));
    if json {
        let doc = serde_json::json!({
            "path": path.display().to_string(),
            "messages": found.messages,
            "dropped": found.dropped,
            "checkpoint_rows": found.checkpoint_rows,
            "checkpoints_incomplete": found.checkpoints_incomplete,
            "finalised": found.finalised,
            "stopped": found.stopped,
            "plate_samples": found.plate_samples,
            "sim_time_first": first.map(|n| n as f64 * 1e-9),
            "sim_time_last": last.map(|n| n as f64 * 1e-9),
            "checkpoints": found.checkpoints,
            "acoustics": found.acoustics,
            "properties": found.properties.iter().map(|(n, t)| (n.clone(), serde_json::Value::String(t.clone()))).collect::<serde_json::Map<String, serde_json::Value>>(),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!("{}: {} messages", path.display(), found.messages);
    let skipped = if found.dropped > 0 {
        format!(
            "; {} of them did not decode and were skipped",
            found.dropped
        )
    } else {
        String::new()
    };
    match (&found.stopped, found.finalised) {
        (Some(why), _) => {
            println!("corrupt: decoding stopped ({why}); what came before is usable{skipped}")
        }
        (None, true) if found.dropped == 0 => println!("finalised: decoded to its footer"),
        (None, true) => println!("finalised, but damaged: read to its footer{skipped}"),
        (None, false) if found.dropped == 0 => println!(
            "not finalised: no footer (cut short, or still being written); every complete \
             message decoded"
        ),
        (None, false) => {
            println!("not finalised: no footer (cut short, or still being written){skipped}")
        }
    }
    // what the session is: its properties, the model's JSON shortened to its first line
    for (name, text) in &found.properties {
        let first = text.lines().next().unwrap_or_default();
        let more = if text.lines().nth(1).is_some() {
            " … (--json gives it whole)"
        } else {
            ""
        };
        println!("{name}: {first}{more}");
    }
    if let (Some(a), Some(b)) = (first, last) {
        println!(
            "{} plate samples, sim_time {:.3} … {:.3}",
            found.plate_samples,
            a as f64 * 1e-9,
            b as f64 * 1e-9
        );
    }
    let a = &found.acoustics;
    if let Some((t0, t1)) = a.seismogram_span {
        println!(
            "seismogram: {} samples of the bottom plate's normal force, sim_time {t0:.3} … {t1:.3}",
            a.seismogram_samples
        );
    }
    if a.song_windows > 0 {
        println!(
            "spectrogram: {} windows{}",
            a.song_windows,
            a.song_share_median
                .map_or(String::new(), |m| format!(", median song share {m:.2}"))
        );
    }
    for (what, count, list) in [
        ("knocks that rang (t, ω_ring)", a.knock_count, &a.knocks),
        ("modes shown (t, ω)", a.mode_count, &a.modes),
    ] {
        if count > 0 {
            const SHOWN: usize = 20;
            let shown: Vec<String> = list
                .iter()
                .take(SHOWN)
                .map(|(t, w)| format!("{t:.2}: {w:.4}π"))
                .collect();
            let more = if count > SHOWN {
                format!(" … and {} more (--json lists them)", count - SHOWN)
            } else {
                String::new()
            };
            println!("{count} {what}: {}{more}", shown.join("; "));
        }
    }
    if found.checkpoints_incomplete > 0 {
        println!(
            "{} checkpoint rows incomplete (a field missing, or over the reader's memory budget): not listed",
            found.checkpoints_incomplete
        );
    }
    if found.checkpoint_rows > found.checkpoints.len() {
        println!(
            "{} checkpoints, the first {} listed:",
            found.checkpoint_rows,
            found.checkpoints.len()
        );
    } else {
        println!("{} checkpoints:", found.checkpoints.len());
    }
    println!(
        "{:>5} {:>12} {:>10} {:>10} {:>18}  intact",
        "k", "t", "step", "bytes", "checksum"
    );
    for c in &found.checkpoints {
        println!(
            "{:>5} {:>12.3} {:>10} {:>10} {:>18}  {}",
            c.index,
            c.t,
            c.step,
            c.bytes,
            format!("{:016x}", c.checksum),
            if c.intact { "yes" } else { "NO" }
        );
    }
    Ok(())
}
