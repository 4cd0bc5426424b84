//! Neighbour search in two levels: a cell list builds an outer Verlet list (half list, cutoff
//! R_i + R_j + skin) in O(N); the pairs the contact pass works on are those of the outer list
//! within R_i + R_j + inner skin, refreshed from it (a linear pass) whenever a sphere has
//! moved half the inner skin, and rebuilt from the cell list only when the outer list can no
//! longer hold every pair that might touch. The pairs carry each pair's tangential history
//! across refreshes and builds (matched by sphere index: indices do not change under a list)
//! and, in state files and renumberings, by the stable ids of the two spheres.
//!
//! Pairs are (i, j) with i a grain and j > i any sphere (grain or plate): plate spheres never
//! interact with plate spheres. The list is sorted by (i, j), independent of the thread
//! count, so force sums over it are deterministic.

use crate::engine::state::particles::{Particles, PeriodicBox, Vec3};
use crate::engine::step::crew::Crew;

/// A Verlet list with per-pair contact history.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    /// First sphere of each pair (a grain).
    pub pair_i: Vec<u32>,
    /// Second sphere of each pair (j > i).
    pub pair_j: Vec<u32>,
    /// Tangential displacement u_t of each pair [d]; zero while the pair does not touch.
    pub shear: Vec<Vec3>,
    /// Effective mass of each pair, 1/(1/m_i + 1/m_j) with a fixed plate's 1/m = 0 [m].
    pub m_eff: Vec<f64>,
    /// R_i + R_j of each pair [d] (the touching distance).
    pub radsum: Vec<f64>,
    /// The pair touched at the last force pass; false implies a zero `shear`.
    pub touching: Vec<bool>,
    /// Grain positions at the last build [d] (wrapped).
    pub(crate) ref_pos: Vec<Vec3>,
    /// Top-plate centre at the last build [d].
    ref_top: Vec3,
    /// Skin [d] of the next full build of the outer list (a change takes effect then).
    pub skin: f64,
    /// Inner skin [d] of the next refresh: the pairs above are those of the outer list that
    /// were within R_i + R_j + inner_skin at the last refresh (≥ `skin`: one level).
    pub inner_skin: f64,
    /// Skin [d] the current pairs were selected with (what the refresh test must use).
    built_skin: f64,
    /// Number of full builds so far (for statistics).
    pub builds: u64,
    /// Number of refreshes of the pairs from the outer list without a full build.
    pub refreshes: u64,
    /// The outer list: every pair within R_i + R_j + `outer_skin` at the last full build,
    /// sorted by (i, j); the pairs above are a subsequence of it.
    outer: OuterList,
}

/// See [`NeighborList::outer`].
#[derive(Debug, Clone, Default)]
struct OuterList {
    pair_i: Vec<u32>,
    pair_j: Vec<u32>,
    m_eff: Vec<f64>,
    radsum: Vec<f64>,
    ref_pos: Vec<Vec3>,
    ref_top: Vec3,
    skin: f64,
}

/// Most cells of a grid (its counts take 4 bytes each).
pub(crate) const MAX_CELLS: usize = 1 << 21;

/// Cell list over the bounded slab occupied by the spheres; periodic in x and y.
struct Cells {
    nx: usize,
    ny: usize,
    nz: usize,
    sx: f64,
    sy: f64,
    sz: f64,
    z0: f64,
    start: Vec<u32>,
    members: Vec<u32>,
    cell_of: Vec<u32>,
    /// Positions and radii of the members, in member order (contiguous per cell).
    mx: Vec<f64>,
    my: Vec<f64>,
    mz: Vec<f64>,
    mr: Vec<f64>,
}

impl Cells {
    fn build(p: &Particles, bx: &PeriodicBox, cell_min: f64) -> Self {
        let nx = ((bx.lx / cell_min).floor() as usize).clamp(1, 1024);
        let ny = ((bx.ly / cell_min).floor() as usize).clamp(1, 1024);
        let (mut zmin, mut zmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for q in &p.pos {
            zmin = zmin.min(q.z);
            zmax = zmax.max(q.z);
        }
        if !zmin.is_finite() {
            zmin = 0.0;
            zmax = 0.0;
        }
        // the z range follows the spheres, so a sphere flung far away (a diverging run, a
        // doctored state) must not grow the grid without bound: past `MAX_CELLS` the layers
        // get thicker instead. Any cell size ≥ cell_min finds every pair, since the cell
        // index stays monotone in z and two spheres within cell_min are ≤ 1 layer apart.
        let max_layers = (MAX_CELLS / (nx.saturating_mul(ny)).max(1)).max(1);
        let nz = (((zmax - zmin) / cell_min).floor() as usize).clamp(1, max_layers);
        let (sx, sy) = (bx.lx / nx as f64, bx.ly / ny as f64);
        let sz = ((zmax - zmin) / nz as f64).max(cell_min);
        let ncell = nx * ny * nz;
        let mut cell_of = Vec::with_capacity(p.len());
        let mut count = vec![0u32; ncell + 1];
        for q in &p.pos {
            let cx = ((q.x / sx) as usize).min(nx - 1);
            let cy = ((q.y / sy) as usize).min(ny - 1);
            let cz = (((q.z - zmin) / sz) as usize).min(nz - 1);
            let c = (cz * ny + cy) * nx + cx;
            cell_of.push(c as u32);
            count[c + 1] += 1;
        }
        for c in 0..ncell {
            count[c + 1] += count[c];
        }
        let start = count.clone();
        let mut fill = count;
        let mut members = vec![0u32; p.len()];
        for (k, &c) in cell_of.iter().enumerate() {
            members[fill[c as usize] as usize] = k as u32;
            fill[c as usize] += 1;
        }
        let mx = members.iter().map(|&k| p.pos[k as usize].x).collect();
        let my = members.iter().map(|&k| p.pos[k as usize].y).collect();
        let mz = members.iter().map(|&k| p.pos[k as usize].z).collect();
        let mr = members.iter().map(|&k| p.radius[k as usize]).collect();
        Self {
            nx,
            ny,
            nz,
            sx,
            sy,
            sz,
            z0: zmin,
            start,
            members,
            cell_of,
            mx,
            my,
            mz,
            mr,
        }
    }

    /// The members of the distinct cells around cell `c` (27 at most; fewer when a dimension
    /// has < 3 cells), as ranges of member slots: the cells x−1, x, x+1 of a row are
    /// contiguous in member order unless the row wraps, so most rows give one range.
    fn around(&self, c: usize, out: &mut Vec<(usize, usize)>) {
        out.clear();
        let cx = c % self.nx;
        let cy = (c / self.nx) % self.ny;
        let cz = c / (self.nx * self.ny);
        let mut xs: Vec<usize> = periodic_neighbours(cx, self.nx)
            .into_iter()
            .flatten()
            .collect();
        xs.sort_unstable();
        let ys = periodic_neighbours(cy, self.ny);
        for dz in -1i64..=1 {
            let z = cz as i64 + dz;
            if z < 0 || z >= self.nz as i64 {
                continue;
            }
            for &y in ys.iter().flatten() {
                let row = (z as usize * self.ny + y) * self.nx;
                // runs of consecutive x cells → one member range each
                let mut k = 0;
                while k < xs.len() {
                    let mut e = k;
                    while e + 1 < xs.len() && xs[e + 1] == xs[e] + 1 {
                        e += 1;
                    }
                    out.push((
                        self.start[row + xs[k]] as usize,
                        self.start[row + xs[e] + 1] as usize,
                    ));
                    k = e + 1;
                }
            }
        }
        let _ = (self.sx, self.sy, self.sz, self.z0);
    }
}

/// Largest squared minimum-image displacement between `now` and `then` [d²] (NaN entries
/// are ignored here; a NaN position is caught by the worker's divergence check).
pub(crate) fn max_displacement2(now: &[Vec3], then: &[Vec3], bx: &PeriodicBox) -> f64 {
    now.iter()
        .zip(then)
        .map(|(a, b)| bx.min_image(a - b).norm_squared())
        .fold(0.0, f64::max)
}

/// Indices c−1, c, c+1 (periodic), without repeats when n < 3.
fn periodic_neighbours(c: usize, n: usize) -> [Option<usize>; 3] {
    match n {
        1 => [Some(0), None, None],
        2 => [Some(0), Some(1), None],
        _ => [Some((c + n - 1) % n), Some(c), Some((c + 1) % n)],
    }
}

impl NeighborList {
    /// A new, empty list with the given outer and inner skins [d].
    pub fn new(skin: f64, inner_skin: f64) -> Self {
        Self {
            skin,
            inner_skin,
            ..Default::default()
        }
    }

    /// Number of pairs in the list.
    pub fn len(&self) -> usize {
        self.pair_i.len()
    }

    /// True if the list has no pairs.
    pub fn is_empty(&self) -> bool {
        self.pair_i.is_empty()
    }

    /// Grain positions at the last build [d] (empty before the first build).
    pub(crate) fn reference_positions(&self) -> &[Vec3] {
        &self.ref_pos
    }

    /// True when the list must be rebuilt: never built, built for another number of grains,
    /// or some sphere has moved more than skin/2 since the last build — a grain (the
    /// largest squared minimum-image displacement from [`Self::reference_positions`],
    /// `max_grain_disp2` [d²], found by the caller while it moves the grains) or the top
    /// plate (whose spheres all move with its centre `top`); the bottom plate is fixed.
    pub(crate) fn must_rebuild(&self, n_grains: usize, max_grain_disp2: f64, top: Vec3) -> bool {
        if self.ref_pos.len() != n_grains || self.builds == 0 {
            return true;
        }
        let lim = 0.25 * self.built_skin * self.built_skin;
        max_grain_disp2 > lim || (top - self.ref_top).norm_squared() > lim
    }

    /// Rebuild the pairs from scratch with a cell list, for the `n_grains` first spheres
    /// against everything; carry the history of pairs that persist (matched by id pair).
    pub fn rebuild(&mut self, p: &Particles, bx: &PeriodicBox, n_grains: usize, top: Vec3) {
        self.rebuild_with(p, bx, n_grains, top, None);
    }

    /// Bring the pairs up to date after [`Self::must_rebuild`] said so: a refresh from the
    /// outer list when it still holds every pair that can touch before the next refresh,
    /// a full build otherwise (the pairs are the same either way: those within
    /// R_i + R_j + inner skin, in (i, j) order, with their histories).
    ///
    /// The outer list holds the pairs within R + s_out at its build; a grain that has since
    /// moved by at most d_o, and moves at most s_in/2 more before the next refresh (that is
    /// the refresh test), can touch only partners that were within R + s_in + 2 d_o at the
    /// build: so the outer list will do while d_o ≤ (s_out − s_in)/2, with d_o the largest
    /// displacement of a grain or of the top plate since the build.
    pub(crate) fn refresh_with(
        &mut self,
        p: &Particles,
        bx: &PeriodicBox,
        n_grains: usize,
        top: Vec3,
        crew: Option<&Crew<'_>>,
    ) {
        let o = &self.outer;
        let s_in = self.inner_skin.min(o.skin);
        let usable = self.builds > 0 && o.ref_pos.len() == n_grains && s_in < o.skin;
        if usable {
            let d_grains = max_displacement2(&p.pos[..n_grains], &o.ref_pos, bx);
            let d2 = d_grains.max((top - o.ref_top).norm_squared());
            let lim = 0.5 * (o.skin - s_in);
            // NaN (a diverged position) fails the test: a full build then reports it
            if d2 <= lim * lim {
                // the outer pairs' histories: those of the pairs in use (a subsequence of
                // the outer list), zero for the rest (they do not touch)
                let mut shear = vec![Vec3::zeros(); o.pair_i.len()];
                let mut c = 0;
                for (k, (&i, &j)) in o.pair_i.iter().zip(&o.pair_j).enumerate() {
                    if c < self.pair_i.len() && self.pair_i[c] == i && self.pair_j[c] == j {
                        shear[k] = self.shear[c];
                        c += 1;
                    }
                }
                debug_assert_eq!(c, self.pair_i.len(), "pairs in use not in the outer list");
                self.select_inner(p, bx, n_grains, top, &shear);
                self.refreshes += 1;
                return;
            }
        }
        self.rebuild_with(p, bx, n_grains, top, crew);
    }

    /// The pairs in use, from the outer list and its histories `shear`: those within
    /// R_i + R_j + inner skin now (all of them with one level), and any with a history.
    fn select_inner(
        &mut self,
        p: &Particles,
        bx: &PeriodicBox,
        n_grains: usize,
        top: Vec3,
        shear: &[Vec3],
    ) {
        let o = &self.outer;
        let s_in = self.inner_skin.min(o.skin);
        let one_level = s_in >= o.skin;
        let n = o.pair_i.len();
        let (pi, pj) = (&mut self.pair_i, &mut self.pair_j);
        let (m_eff, radsum) = (&mut self.m_eff, &mut self.radsum);
        let (sh, touching) = (&mut self.shear, &mut self.touching);
        // every outer pair written at slot `kept`, which advances only for a pair kept: no
        // branch on the distance (as unpredictable here as in the contact pass)
        pi.resize(n, 0);
        pj.resize(n, 0);
        m_eff.resize(n, 0.0);
        radsum.resize(n, 0.0);
        sh.resize(n, Vec3::zeros());
        touching.resize(n, false);
        let mut kept = 0;
        #[allow(clippy::needless_range_loop)] // k indexes the outer list's five arrays
        for k in 0..n {
            let (i, j) = (o.pair_i[k], o.pair_j[k]);
            let d = bx.min_image(p.pos[i as usize] - p.pos[j as usize]);
            let cut = o.radsum[k] + s_in;
            let has_history = shear[k] != Vec3::zeros();
            let keep = one_level | has_history | (d.norm_squared() < cut * cut);
            pi[kept] = i;
            pj[kept] = j;
            m_eff[kept] = o.m_eff[k];
            radsum[kept] = o.radsum[k];
            sh[kept] = shear[k];
            touching[kept] = has_history;
            kept += keep as usize;
        }
        pi.truncate(kept);
        pj.truncate(kept);
        m_eff.truncate(kept);
        radsum.truncate(kept);
        sh.truncate(kept);
        touching.truncate(kept);
        self.ref_pos = p.pos[..n_grains].to_vec();
        self.ref_top = top;
        self.built_skin = s_in;
    }

    /// [`Self::rebuild`], with the grains' candidate search split between the threads of
    /// `crew` when given (the list is the same either way).
    pub(crate) fn rebuild_with(
        &mut self,
        p: &Particles,
        bx: &PeriodicBox,
        n_grains: usize,
        top: Vec3,
        crew: Option<&Crew<'_>>,
    ) {
        let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
        let cell_min = 2.0 * rmax + self.skin;
        let cells = Cells::build(p, bx, cell_min);
        let skin = self.skin;

        // candidate partners of each grain, in parallel chunks, concatenated in grain order
        const CHUNK: usize = 64;
        let chunk = |start: usize| {
            let mut pi = Vec::new();
            let mut pj = Vec::new();
            let mut around = Vec::with_capacity(9);
            let mut found: Vec<u32> = Vec::with_capacity(32);
            for i in start..(start + CHUNK).min(n_grains) {
                cells.around(cells.cell_of[i] as usize, &mut around);
                let (xi, ri) = (p.pos[i], p.radius[i]);
                // candidates of the surrounding cells, appended without a branch
                let room: usize = around.iter().map(|&(a, b)| b - a).sum();
                if found.len() < room {
                    found.resize(room, 0);
                }
                let mut count = 0;
                let ii = i as u32;
                for &(a, b) in &around {
                    let members = cells.members[a..b]
                        .iter()
                        .zip(&cells.mx[a..b])
                        .zip(&cells.my[a..b])
                        .zip(&cells.mz[a..b])
                        .zip(&cells.mr[a..b]);
                    for ((((&j, &x), &y), &z), &r) in members {
                        let dx = PeriodicBox::min_image_1d(xi.x - x, bx.lx);
                        let dy = PeriodicBox::min_image_1d(xi.y - y, bx.ly);
                        let dz = xi.z - z;
                        let cut = (ri + r) + skin;
                        let keep = (j > ii) & (dx * dx + dy * dy + dz * dz < cut * cut);
                        found[count] = j;
                        count += keep as usize;
                    }
                }
                let found = &mut found[..count];
                found.sort_unstable();
                for &j in found.iter() {
                    pi.push(i as u32);
                    pj.push(j);
                }
            }
            (pi, pj)
        };
        let n_chunks = n_grains.div_ceil(CHUNK);
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = if let Some(c) = crew {
            // contiguous runs of chunks, one per thread, concatenated in thread order
            let k = c.threads();
            let runs = c.each(|t| {
                (t * n_chunks / k..(t + 1) * n_chunks / k)
                    .map(|q| chunk(q * CHUNK))
                    .collect::<Vec<_>>()
            });
            runs.into_iter().flatten().collect()
        } else {
            (0..n_chunks).map(|q| chunk(q * CHUNK)).collect()
        };
        let total: usize = chunks.iter().map(|c| c.0.len()).sum();
        let mut new_i = Vec::with_capacity(total);
        let mut new_j = Vec::with_capacity(total);
        for (a, b) in chunks {
            new_i.extend_from_slice(&a);
            new_j.extend_from_slice(&b);
        }

        // carry history across the rebuild, matched by (i, j): sphere indices do not change
        // between builds (renumbering the grains starts a new list, with the histories
        // carried by id), and both lists are sorted by them
        let key = |i: u32, j: u32| -> u64 { ((i as u64) << 32) | j as u64 };
        let mut old: Vec<(u64, Vec3)> = self
            .pair_i
            .iter()
            .zip(&self.pair_j)
            .zip(&self.shear)
            .filter(|(_, s)| **s != Vec3::zeros())
            .map(|((&i, &j), s)| (key(i, j), *s))
            .collect();
        if !old.windows(2).all(|w| w[0].0 < w[1].0) {
            old.sort_unstable_by_key(|e| e.0);
        }
        let new_keys: Vec<u64> = new_i.iter().zip(&new_j).map(|(&i, &j)| key(i, j)).collect();
        let mut shear = Vec::with_capacity(total);
        if new_keys.windows(2).all(|w| w[0] < w[1]) {
            // both sorted (as built above): merge
            let mut c = 0;
            for &k in &new_keys {
                while c < old.len() && old[c].0 < k {
                    c += 1;
                }
                shear.push(match old.get(c) {
                    Some(e) if e.0 == k => e.1,
                    _ => Vec3::zeros(),
                });
            }
        } else {
            for &k in &new_keys {
                shear.push(match old.binary_search_by_key(&k, |e| e.0) {
                    Ok(pos) => old[pos].1,
                    Err(_) => Vec3::zeros(),
                });
            }
        }
        let carried = old.len();
        let kept = shear.iter().filter(|s| **s != Vec3::zeros()).count();
        debug_assert!(kept <= carried);

        let m_eff = new_i
            .iter()
            .zip(&new_j)
            .map(|(&i, &j)| 1.0 / (p.inv_contact_mass[i as usize] + p.inv_contact_mass[j as usize]))
            .collect();
        let radsum = new_i
            .iter()
            .zip(&new_j)
            .map(|(&i, &j)| p.radius[i as usize] + p.radius[j as usize])
            .collect();
        self.outer = OuterList {
            pair_i: new_i,
            pair_j: new_j,
            m_eff,
            radsum,
            ref_pos: p.pos[..n_grains].to_vec(),
            ref_top: top,
            skin,
        };
        self.select_inner(p, bx, n_grains, top, &shear);
        self.builds += 1;
    }

    /// The contact histories of touching pairs, as (id_a, id_b, u_t) with id_a < id_b,
    /// sorted, u_t oriented from a to b (the tangential displacement of a relative to b:
    /// it changes sign with the order of the pair).
    pub fn histories(&self, p: &Particles) -> Vec<(u32, u32, Vec3)> {
        let mut out: Vec<(u32, u32, Vec3)> = self
            .pair_i
            .iter()
            .zip(&self.pair_j)
            .zip(&self.shear)
            .filter(|(_, s)| **s != Vec3::zeros())
            .map(|((&i, &j), s)| {
                let (a, b) = (p.id[i as usize], p.id[j as usize]);
                if a < b {
                    (a, b, *s)
                } else {
                    (b, a, -*s)
                }
            })
            .collect();
        out.sort_unstable_by_key(|e| (e.0, e.1));
        out
    }

    /// Install histories (from a saved state) into the current list; pairs not in the list
    /// are dropped. Returns how many were installed.
    pub(crate) fn install_histories(&mut self, p: &Particles, hist: &[(u32, u32, Vec3)]) -> usize {
        let mut installed = 0;
        for (k, (&i, &j)) in self.pair_i.iter().zip(&self.pair_j).enumerate() {
            let (a, b) = (p.id[i as usize], p.id[j as usize]);
            let (key, sign) = if a < b { ((a, b), 1.0) } else { ((b, a), -1.0) };
            if let Ok(pos) = hist.binary_search_by_key(&key, |e| (e.0, e.1)) {
                self.shear[k] = hist[pos].2 * sign;
                self.touching[k] = true;
                installed += 1;
            }
        }
        installed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::state::particles::Body;
    use crate::engine::state::rng::Rng;

    fn random_particles(n: usize, bx: &PeriodicBox, zmax: f64, seed: u64) -> Particles {
        let mut rng = Rng::new(seed);
        let mut p = Particles::default();
        for k in 0..n {
            let pos = Vec3::new(
                rng.range(0.0, bx.lx),
                rng.range(0.0, bx.ly),
                rng.range(0.0, zmax),
            );
            let r = rng.range(0.4, 0.6);
            p.push(
                k as u32,
                Body::Grain,
                r,
                1.0,
                1.0,
                pos,
                Vec3::zeros(),
                Vec3::zeros(),
            );
        }
        p
    }

    /// The cell-list pairs are exactly the brute-force O(N²) pairs with minimum image,
    /// including pairs across the periodic edges (many sit within a cutoff of an edge).
    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs() {
        let mut across_edge = 0;
        for (seed, n_grains, n) in [(1u64, 400usize, 500usize), (2, 700, 700), (3, 50, 300)] {
            let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
            let p = random_particles(n, &bx, 8.0, seed);
            let mut nl = NeighborList::new(0.25, 0.25);
            nl.rebuild(&p, &bx, n_grains, Vec3::zeros());
            let mut brute = Vec::new();
            for i in 0..n_grains {
                for j in (i + 1)..n {
                    let raw = p.pos[i] - p.pos[j];
                    let d = bx.min_image_any(raw);
                    let cut = p.radius[i] + p.radius[j] + 0.25;
                    if d.norm_squared() < cut * cut {
                        brute.push((i as u32, j as u32));
                        if (d - raw).norm() > 1.0 {
                            across_edge += 1;
                        }
                    }
                }
            }
            let got: Vec<(u32, u32)> = nl.pair_i.iter().cloned().zip(nl.pair_j.clone()).collect();
            assert_eq!(got, brute, "seed {seed}");
        }
        assert!(
            across_edge > 10,
            "test must exercise the periodic edges ({across_edge})"
        );
    }

    /// Two levels: after random moves of up to half the inner skin between refreshes, the
    /// pairs in use are exactly the brute-force pairs within R + inner skin at the last
    /// refresh, refreshes happen without full builds while the outer list covers them, a
    /// full build comes when it no longer does, and histories ride through refreshes.
    #[test]
    fn refreshed_pairs_are_the_brute_force_pairs_within_the_inner_skin() {
        let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
        let (n, s_out, s_in) = (500usize, 0.2, 0.04);
        let mut p = random_particles(n, &bx, 8.0, 4);
        let mut nl = NeighborList::new(s_out, s_in);
        nl.rebuild(&p, &bx, n, Vec3::zeros());
        let brute = |p: &Particles| {
            let mut v = Vec::new();
            for i in 0..n {
                for j in (i + 1)..n {
                    let d = bx.min_image_any(p.pos[i] - p.pos[j]);
                    let cut = p.radius[i] + p.radius[j] + s_in;
                    if d.norm_squared() < cut * cut {
                        v.push((i as u32, j as u32));
                    }
                }
            }
            v
        };
        let got = |nl: &NeighborList| -> Vec<(u32, u32)> {
            nl.pair_i.iter().cloned().zip(nl.pair_j.clone()).collect()
        };
        assert_eq!(got(&nl), brute(&p));
        // a history on the first pair, to be carried along
        nl.shear[0] = Vec3::new(0.1, 0.2, 0.3);
        let (i0, j0) = (nl.pair_i[0], nl.pair_j[0]);
        let mut rng = Rng::new(77);
        // every sphere but the first pair's drifts in its own direction, by 0.7 s_in/2
        // (0.014 d) per round: less than the refresh test allows
        let drift: Vec<Vec3> = (0..n)
            .map(|_| {
                let d = Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                );
                d * (0.7 * 0.5 * s_in / d.norm())
            })
            .collect();
        let mut builds_seen = 0;
        for round in 0..12 {
            for (k, (x, d)) in p.pos.iter_mut().zip(&drift).enumerate() {
                if k as u32 != i0 && k as u32 != j0 {
                    *x += d;
                    bx.wrap(x);
                }
            }
            let before = nl.builds;
            nl.refresh_with(&p, &bx, n, Vec3::zeros(), None);
            builds_seen += (nl.builds - before) as usize;
            assert_eq!(got(&nl), brute(&p), "round {round}");
            let k0 = (0..nl.len())
                .find(|&k| (nl.pair_i[k], nl.pair_j[k]) == (i0, j0))
                .expect("the pair with a history stays listed");
            assert_eq!(nl.shear[k0], Vec3::new(0.1, 0.2, 0.3), "round {round}");
            assert!(nl.touching[k0]);
        }
        // 12 rounds of 0.014 d each: the outer list (skin 0.2, good for grains that moved up
        // to (0.2 − 0.04)/2 = 0.08 d) serves five rounds, then is rebuilt (after the sixth)
        assert!(nl.refreshes >= 4, "refreshes {}", nl.refreshes);
        assert!(
            builds_seen >= 1,
            "a full build must come once the outer list is used up"
        );
    }

    /// A sphere flung 10¹⁵ d away (a diverging run, a doctored state) neither grows the grid
    /// past its budget nor loses a pair: the list is still exactly the brute-force one.
    #[test]
    fn a_far_flung_sphere_keeps_the_grid_bounded_and_the_pairs_exact() {
        let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
        let n = 300;
        let mut p = random_particles(n, &bx, 6.0, 11);
        p.pos[7].z = 1e15;
        // a second sphere just beside the far one: their pair must be found too
        p.pos[8] = p.pos[7] + Vec3::new(0.9, 0.0, 0.0);
        let cells = Cells::build(&p, &bx, 1.25);
        assert!(cells.nx * cells.ny * cells.nz <= MAX_CELLS);
        let mut nl = NeighborList::new(0.25, 0.25);
        nl.rebuild(&p, &bx, n, Vec3::zeros());
        let mut brute = Vec::new();
        for i in 0..n {
            for j in (i + 1)..n {
                let d = bx.min_image_any(p.pos[i] - p.pos[j]);
                let cut = p.radius[i] + p.radius[j] + 0.25;
                if d.norm_squared() < cut * cut {
                    brute.push((i as u32, j as u32));
                }
            }
        }
        assert!(brute.contains(&(7, 8)));
        let got: Vec<(u32, u32)> = nl.pair_i.iter().cloned().zip(nl.pair_j.clone()).collect();
        assert_eq!(got, brute);
    }

    /// A history survives a rebuild (also after the sphere wrapped around the box, which
    /// changes nothing keyed by id).
    #[test]
    fn history_survives_rebuild_and_wrap() {
        let bx = PeriodicBox { lx: 20.0, ly: 5.0 };
        let mut p = random_particles(300, &bx, 6.0, 9);
        let mut nl = NeighborList::new(0.25, 0.25);
        nl.rebuild(&p, &bx, 300, Vec3::zeros());
        for (k, s) in nl.shear.iter_mut().enumerate() {
            *s = Vec3::new(k as f64 + 1.0, 0.5, 0.25);
        }
        let before = nl.histories(&p);
        // move a sphere across the x edge and wrap it back into the box
        let i = 5;
        p.pos[i].x = 19.99;
        let mut q = p.pos[i] + Vec3::new(0.02, 0.0, 0.0);
        let img = bx.wrap(&mut q);
        assert_eq!(img, [1, 0]);
        p.pos[i] = q;
        nl.rebuild(&p, &bx, 300, Vec3::zeros());
        let after = nl.histories(&p);
        for h in &after {
            assert!(before.contains(h), "history invented: {h:?}");
        }
        let untouched: Vec<_> = before.iter().filter(|h| h.0 != 5 && h.1 != 5).collect();
        for h in untouched {
            assert!(after.contains(h), "history lost: {h:?}");
        }
    }
}
