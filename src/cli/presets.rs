//! `fault-lab presets`: the named configurations, their shipped states and what each shows.

use anyhow::Result;

pub(super) fn cmd_presets() -> Result<()> {
    for p in crate::engine::io::shipped::PRESETS {
        println!("{:<14} {}", p.name, p.summary);
        let o = if p.overrides.is_empty() {
            "SPEC's defaults".to_string()
        } else {
            p.overrides.join(" ")
        };
        println!("{:<14} config: {o}; state made with `{}`", "", p.made_with);
        let af = p
            .world()
            .map(|w| format!("{:.4}π", w.omega_af() / std::f64::consts::PI))
            .unwrap_or_else(|e| format!("(state unusable: {e})"));
        match p.ring {
            Some(r) => println!(
                "{:<14} ω_ring (measured) = {:.4}π ± {:.4}π, Γ = {:.4} ± {:.4} (`{}`); ω_AF (Eq. 1) = {af}",
                "",
                r.omega / std::f64::consts::PI,
                r.omega_se / std::f64::consts::PI,
                r.gamma,
                r.gamma_se,
                r.measured_with
            ),
            None => println!("{:<14} ω_ring not measured; ω_AF (Eq. 1) = {af}", ""),
        }
    }
    Ok(())
}
