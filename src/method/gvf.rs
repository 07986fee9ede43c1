//! Step 2: the gradient vector flow field (Xu & Prince) of the lumen's edge
//! map, over the region of interest only, spacing-aware.
//!
//! `f = |∇(G_σ * B)|²`, normalised to [0, 1]; `V = (u, v, w)` minimises
//! `∫ μ|∇V|² + |∇f|² |V − ∇f|²`, solved by the explicit iteration
//! `V ← V + Δt (μ ∇²V − (V − ∇f) |∇f|²)` with Δt inside the stability bound.
//! Inside a tube `V` points from the axis to the nearest wall.

use glam::DVec3;
use ndarray::Array3;

use crate::core::config::GvfConfig;
use crate::field::volume::Field3;

/// The GVF field, one [`Field3`] per component (same box as the input).
#[derive(Debug, Clone)]
pub struct GvfField {
    pub u: Field3,
    pub v: Field3,
    pub w: Field3,
    /// Time step used, in the units of μ (mm² per unit time → time).
    pub time_step: f64,
    /// Largest |V| over the box, in 1/mm.
    pub max_magnitude: f64,
}

impl GvfField {
    /// `V` at a point (trilinear), zero outside the box or the study.
    pub fn at(&self, p_mm: DVec3) -> DVec3 {
        let v = DVec3::new(
            self.u.sample(p_mm),
            self.v.sample(p_mm),
            self.w.sample(p_mm),
        );
        if v.is_finite() { v } else { DVec3::ZERO }
    }

    /// The external force of eq. (4): the mean of `V` at the six axis
    /// neighbours one voxel away.
    pub fn external_force(&self, p_mm: DVec3) -> DVec3 {
        let s = self.u.spacing_mm;
        let mut acc = DVec3::ZERO;
        for a in 0..3 {
            let mut d = DVec3::ZERO;
            d[a] = s[a];
            acc += self.at(p_mm + d) + self.at(p_mm - d);
        }
        acc / 6.0
    }
}

#[inline]
fn idx(d: [usize; 3], i: usize, j: usize, k: usize) -> usize {
    (k * d[1] + j) * d[0] + i
}

/// Central-difference gradient (per mm) of a flat field with clamped borders
/// (one-sided differences there). Row by row ([`gradient_row`]); the
/// test holds it equal to [`gradient_reference`], the per-voxel form.
#[cfg(test)]
fn gradient(f: &[f32], d: [usize; 3], h: DVec3) -> [Vec<f32>; 3] {
    let n = f.len();
    let mut g = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    gradient_into(f, d, h, &mut g, |j, k| idx(d, 0, j, k));
    g
}

/// The central-difference gradient (per mm) of `f`, clamped borders, written
/// into `out`, row `(j, k)` of the box starting at
/// `out`'s index `row_at(j, k)` (another layout, such as [`Ghosted`]).
#[inline(always)]
fn gradient_into(
    f: &[f32],
    d: [usize; 3],
    h: DVec3,
    out: &mut [Vec<f32>; 3],
    row_at: impl Fn(usize, usize) -> usize,
) {
    let nx = d[0];
    let [gx, gy, gz] = out;
    for k in 0..d[2] {
        for j in 0..d[1] {
            let r = row_at(j, k);
            let row = (&mut gx[r..r + nx], &mut gy[r..r + nx], &mut gz[r..r + nx]);
            gradient_row(f, d, h, (j, k), row);
        }
    }
}

/// The gradient along row `j` of plane `k` into `(ox, oy, oz)`: the
/// interior of the row is one vectorisable run.
#[inline(always)]
fn gradient_row(
    f: &[f32],
    d: [usize; 3],
    h: DVec3,
    (j, k): (usize, usize),
    (ox, oy, oz): (&mut [f32], &mut [f32], &mut [f32]),
) {
    let nx = d[0];
    if nx == 0 {
        return;
    }
    let inv = |span: usize, h: f64| (1.0 / ((span.max(1) as f64) * h)) as f32;
    let (km, kp) = (k.saturating_sub(1), (k + 1).min(d[2] - 1));
    let iz = inv(kp - km, h.z);
    let (jm, jp) = (j.saturating_sub(1), (j + 1).min(d[1] - 1));
    let iy = inv(jp - jm, h.y);
    let r = idx(d, 0, j, k);
    let row = &f[r..r + nx];
    let (ym, yp) = (&f[idx(d, 0, jm, k)..][..nx], &f[idx(d, 0, jp, k)..][..nx]);
    let (zm, zp) = (&f[idx(d, 0, j, km)..][..nx], &f[idx(d, 0, j, kp)..][..nx]);
    for i in 0..nx {
        oy[i] = (yp[i] - ym[i]) * iy;
        oz[i] = (zp[i] - zm[i]) * iz;
    }
    if nx == 1 {
        ox[0] = 0.0;
        return;
    }
    let (ie, ic) = (inv(1, h.x), inv(2, h.x));
    ox[0] = (row[1] - row[0]) * ie;
    ox[nx - 1] = (row[nx - 1] - row[nx - 2]) * ie;
    for i in 1..nx - 1 {
        ox[i] = (row[i + 1] - row[i - 1]) * ic;
    }
}

/// The plain per-voxel form of [`gradient`], kept as its reference.
#[cfg(test)]
fn gradient_reference(f: &[f32], d: [usize; 3], h: DVec3) -> [Vec<f32>; 3] {
    let n = f.len();
    let mut g = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let c = idx(d, i, j, k);
                let (im, ip) = (i.saturating_sub(1), (i + 1).min(d[0] - 1));
                let (jm, jp) = (j.saturating_sub(1), (j + 1).min(d[1] - 1));
                let (km, kp) = (k.saturating_sub(1), (k + 1).min(d[2] - 1));
                let inv = |span: usize, h: f64| (1.0 / ((span.max(1) as f64) * h)) as f32;
                g[0][c] = (f[idx(d, ip, j, k)] - f[idx(d, im, j, k)]) * inv(ip - im, h.x);
                g[1][c] = (f[idx(d, i, jp, k)] - f[idx(d, i, jm, k)]) * inv(jp - jm, h.y);
                g[2][c] = (f[idx(d, i, j, kp)] - f[idx(d, i, j, km)]) * inv(kp - km, h.z);
            }
        }
    }
    g
}

/// Constants of one explicit GVF step.
#[derive(Debug, Clone, Copy)]
struct StepCoefficients {
    /// μ·Δt
    mu_dt: f32,
    /// 1/h² per axis, mm⁻²
    cx: f32,
    cy: f32,
    cz: f32,
    /// Δt
    dt: f32,
}

/// One voxel of [`step`]: `uc` with its six neighbours, `g` and `b`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cell(
    c: StepCoefficients,
    uc: f32,
    xm: f32,
    xp: f32,
    ym: f32,
    yp: f32,
    zm: f32,
    zp: f32,
    g: f32,
    b: f32,
) -> f32 {
    let lap =
        c.cx * (xm + xp - 2.0 * uc) + c.cy * (ym + yp - 2.0 * uc) + c.cz * (zm + zp - 2.0 * uc);
    uc + c.mu_dt * lap - c.dt * b * (uc - g)
}

/// A box's dimensions with a ghost layer one voxel deep on every face,
/// each face ghost a copy of the voxel inside it (the edge and corner
/// ghosts are never read for a box voxel): the mirrored (Neumann) border
/// of the step, which can then run over whole planes without a branch.
#[derive(Debug, Clone, Copy)]
struct Ghosted {
    /// The box's own dimensions (x, y, z).
    d: [usize; 3],
}

impl Ghosted {
    /// Row length and plane size of the ghosted layout.
    fn strides(self) -> (usize, usize) {
        let row = self.d[0] + 2;
        (row, row * (self.d[1] + 2))
    }

    fn len(self) -> usize {
        self.strides().1 * (self.d[2] + 2)
    }

    /// Where box voxel `(i, j, k)` lies in the ghosted layout.
    fn at(self, i: usize, j: usize, k: usize) -> usize {
        let (row, plane) = self.strides();
        (k + 1) * plane + (j + 1) * row + i + 1
    }

    /// `src` (box layout) in the ghosted layout, its ghosts set.
    #[cfg(test)]
    fn pad(self, src: &[f32]) -> Vec<f32> {
        let mut out = vec![0f32; self.len()];
        let nx = self.d[0];
        for k in 0..self.d[2] {
            for j in 0..self.d[1] {
                let from = idx(self.d, 0, j, k);
                let to = self.at(0, j, k);
                out[to..to + nx].copy_from_slice(&src[from..from + nx]);
            }
        }
        self.refresh(&mut out);
        out
    }

    /// The box layout of a ghosted field.
    #[inline(always)]
    fn unpad(self, src: &[f32]) -> Vec<f32> {
        let nx = self.d[0];
        let mut out = Vec::with_capacity(nx * self.d[1] * self.d[2]);
        for k in 0..self.d[2] {
            for j in 0..self.d[1] {
                let from = self.at(0, j, k);
                out.extend_from_slice(&src[from..from + nx]);
            }
        }
        out
    }

    /// Sets every ghost (face, edge and corner) of `u` to 0, the box's
    /// voxels left as they are.
    #[inline(always)]
    fn zero_ghosts(self, u: &mut [f32]) {
        let [nx, ny, nz] = self.d;
        let (row, plane) = self.strides();
        u[..plane].fill(0.0);
        u[(nz + 1) * plane..].fill(0.0);
        for k in 1..=nz {
            let p = &mut u[k * plane..(k + 1) * plane];
            p[..row].fill(0.0);
            p[(ny + 1) * row..].fill(0.0);
            for j in 1..=ny {
                p[j * row] = 0.0;
                p[j * row + nx + 1] = 0.0;
            }
        }
    }

    /// Sets every face ghost to the voxel inside it (the step reads no
    /// edge or corner ghost).
    #[inline(always)]
    fn refresh(self, u: &mut [f32]) {
        let [nx, ny, nz] = self.d;
        if nx == 0 || ny == 0 || nz == 0 {
            return; // an empty box: nothing inside, no ghost to set
        }
        let (row, plane) = self.strides();
        for k in 0..nz {
            for j in 0..ny {
                let first = self.at(0, j, k);
                let row = &mut u[first - 1..first + nx + 1];
                row[0] = row[1];
                row[nx + 1] = row[nx];
            }
            let (bottom, top) = (self.at(0, 0, k), self.at(0, ny - 1, k));
            u.copy_within(bottom..bottom + nx, bottom - row);
            u.copy_within(top..top + nx, top + row);
        }
        let (first, last) = (plane, nz * plane);
        u.copy_within(first..first + plane, 0);
        u.copy_within(last..last + plane, last + plane);
    }
}

/// One explicit step for one component, `out = u + μΔt ∇²u − Δt b (u − g)`,
/// with mirrored (Neumann) borders, on fields in the [`Ghosted`] layout:
/// one flat run over the box's planes (it vectorises; the ghosts it
/// computes on the way are garbage), then the ghosts of `out` refreshed.
/// Inlined into each compilation of [`compute_from`] (for the baseline CPU
/// and for AVX2). [`step_reference`] is the plain version a test holds it
/// equal to.
#[inline(always)]
fn step(s: StepInput, c: StepCoefficients, out: &mut [f32]) {
    step_run(s, c, out);
    s.layout.refresh(out);
}

/// What one step of one component reads, each in the ghosted `layout`:
/// the component `u`, its target `g` (that component of ∇f) and the
/// weight `b` (|∇f|²).
#[derive(Clone, Copy)]
struct StepInput<'a> {
    u: &'a [f32],
    g: &'a [f32],
    b: &'a [f32],
    layout: Ghosted,
}

/// The body of [`step`] but the ghosts' refresh.
#[inline(always)]
fn step_run(s: StepInput, c: StepCoefficients, out: &mut [f32]) {
    let StepInput { u, g, b, layout } = s;
    let (row, plane) = layout.strides();
    // planes 1..=nz whole: every neighbour of every voxel of the run lies
    // in the ghosted array
    let (start, end) = (plane, plane * (layout.d[2] + 1));
    let n = end - start;
    let uc = &u[start..end];
    let (xm, xp) = (&u[start - 1..][..n], &u[start + 1..][..n]);
    let (ym, yp) = (&u[start - row..][..n], &u[start + row..][..n]);
    let (zm, zp) = (&u[start - plane..][..n], &u[start + plane..][..n]);
    let (gr, br) = (&g[start..end], &b[start..end]);
    let o = &mut out[start..end];
    for i in 0..n {
        o[i] = cell(
            c, uc[i], xm[i], xp[i], ym[i], yp[i], zm[i], zp[i], gr[i], br[i],
        );
    }
}

/// The plain per-voxel form of [`step`], kept as its reference.
#[cfg(test)]
fn step_reference(
    (u, g, b): (&[f32], &[f32], &[f32]),
    d: [usize; 3],
    c: StepCoefficients,
    out: &mut [f32],
) {
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let at = |i: usize, j: usize, k: usize| u[idx(d, i, j, k)];
                let (im, ip) = (i.saturating_sub(1), (i + 1).min(d[0] - 1));
                let (jm, jp) = (j.saturating_sub(1), (j + 1).min(d[1] - 1));
                let (km, kp) = (k.saturating_sub(1), (k + 1).min(d[2] - 1));
                let uc = at(i, j, k);
                let lap = c.cx * (at(im, j, k) + at(ip, j, k) - 2.0 * uc)
                    + c.cy * (at(i, jm, k) + at(i, jp, k) - 2.0 * uc)
                    + c.cz * (at(i, j, km) + at(i, j, kp) - 2.0 * uc);
                let n = idx(d, i, j, k);
                out[n] = uc + c.mu_dt * lap - c.dt * b[n] * (uc - g[n]);
            }
        }
    }
}

/// The edge map `f = |∇S|²` of the smoothed field `s`, normalised: by the
/// largest `|∇S|²` a step smoothed by `sigma_mm` can have (so that boxes
/// of one study share one scale, which the warm start needs), or by the
/// box's own maximum.
#[inline(always)]
fn edge_map(s: &[f32], d: [usize; 3], h: DVec3, sigma_mm: Option<f64>, f: &mut Vec<f32>) {
    let nx = d[0];
    // every voxel is written below: what a reused buffer held is not read
    f.resize(s.len(), 0.0);
    let mut g = [vec![0f32; nx], vec![0f32; nx], vec![0f32; nx]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            let [gx, gy, gz] = &mut g;
            gradient_row(s, d, h, (j, k), (gx, gy, gz));
            let r = idx(d, 0, j, k);
            for (i, out) in f[r..r + nx].iter_mut().enumerate() {
                *out = gx[i] * gx[i] + gy[i] * gy[i] + gz[i] * gz[i];
            }
        }
    }
    let fmax = match sigma_mm.filter(|s| *s > 0.0) {
        Some(sigma) => (1.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt())).powi(2) as f32,
        None => f.iter().cloned().fold(0f32, f32::max),
    };
    if fmax > 0.0 {
        f.iter_mut().for_each(|x| *x = (*x / fmax).min(1.0));
    }
}

/// Copies the field `warm` (over another box of the same study) into `cur`
/// (box voxel `(i, j, k)` at index `at(i, j, k)`) where the two boxes
/// overlap, a row's overlap at a time.
#[inline(always)]
fn warm_start(
    cur: &mut [Vec<f32>; 3],
    lumen: &Field3,
    warm: &GvfField,
    at: impl Fn(usize, usize, usize) -> usize,
) {
    let d = lumen.dims();
    let wd = warm.u.dims();
    let (wo, o) = (warm.u.origin, lumen.origin);
    // the overlap along each axis, in this box's indices
    let span = |a: usize| {
        let lo = wo[a].max(o[a]);
        let hi = (wo[a] + wd[a]).min(o[a] + d[a]);
        (lo < hi).then(|| (lo - o[a], hi - o[a]))
    };
    let (Some((i0, i1)), Some((j0, j1)), Some((k0, k1))) = (span(0), span(1), span(2)) else {
        return;
    };
    let sources = [&warm.u.data, &warm.v.data, &warm.w.data];
    for (dst, src) in cur.iter_mut().zip(sources) {
        let Some(src) = src.as_slice() else {
            continue; // a GVF component is always in standard layout
        };
        for k in k0..k1 {
            for j in j0..j1 {
                let (gi, gj, gk) = (o[0] + i0 - wo[0], o[1] + j - wo[1], o[2] + k - wo[2]);
                let from = (gk * wd[1] + gj) * wd[0] + gi;
                let to = at(i0, j, k);
                dst[to..to + (i1 - i0)].copy_from_slice(&src[from..from + (i1 - i0)]);
            }
        }
    }
}

/// The larger of `m` and `x`, a NaN `x` passed over (as `f32::max` and
/// `f64::max` do when `m` is a number).
#[inline(always)]
fn pick<T: PartialOrd>(m: T, x: T) -> T {
    if x > m { x } else { m }
}

/// The largest of 0 and `values`, NaNs passed over: what a fold with
/// `f32::max` from 0 gives, taken in eight lanes that vectorise (the
/// largest of a set does not depend on the order it is taken in). (Where
/// the largest is a zero, this gives +0 and the fold either zero; the
/// values here, sums of squares, are never −0.)
#[inline(always)]
fn largest(values: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let chunks = values.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, x) in lanes.iter_mut().zip(c) {
            *l = pick(*l, *x);
        }
    }
    rest.iter()
        .copied()
        .fold(lanes.into_iter().fold(0f32, pick), pick)
}

/// The largest squared length (in f64) of the vectors `(u, v, w)[i]`, and
/// 0: as [`largest`], in eight lanes.
#[inline(always)]
fn largest_norm2([u, v, w]: &[Vec<f32>; 3]) -> f64 {
    let norm2 =
        |a: f32, b: f32, c: f32| (a as f64).powi(2) + (b as f64).powi(2) + (c as f64).powi(2);
    let mut lanes = [0f64; 8];
    let (cu, cv, cw) = (u.chunks_exact(8), v.chunks_exact(8), w.chunks_exact(8));
    let rest = (cu.remainder(), cv.remainder(), cw.remainder());
    for ((a, b), c) in cu.zip(cv).zip(cw) {
        for l in 0..8 {
            lanes[l] = pick(lanes[l], norm2(a[l], b[l], c[l]));
        }
    }
    let mut m = lanes.into_iter().fold(0f64, pick);
    for ((a, b), c) in rest.0.iter().zip(rest.1).zip(rest.2) {
        m = pick(m, norm2(*a, *b, *c));
    }
    m
}

/// Computes the GVF of the smoothed lumen field `lumen` (values in [0, 1]).
pub fn compute(lumen: &Field3, cfg: &GvfConfig) -> GvfField {
    compute_from(lumen, cfg, cfg.iterations, None, None)
}

/// The buffers a box's GVF is worked out in, kept from box to box by the
/// tracker: the boxes along a tube are about one size, so a box then
/// needs no allocation and no clearing but of its ghosts (at 5,600 voxels
/// a box, the fresh zeroed buffers had cost a third of the work of the
/// iterations). What a buffer held before is never read: each is written
/// whole before use.
#[derive(Debug, Default)]
pub struct GvfScratch {
    /// The edge map `f`, box layout.
    edge: Vec<f32>,
    /// ∇f, ghosted layout (ghosts 0).
    g: [Vec<f32>; 3],
    /// |∇f|², ghosted layout.
    b: Vec<f32>,
    /// The field being iterated and the next step's, ghosted layout.
    cur: [Vec<f32>; 3],
    next: [Vec<f32>; 3],
}

/// The GVF with `iterations` steps, warm-started from `warm` (a field over
/// another box of the same study) where the boxes overlap, and from ∇f
/// elsewhere: the incremental update as the region of interest moves.
/// `sigma_mm`, the smoothing of the field, fixes the edge map's scale (one
/// for every box of a study); `None` scales each box by its own maximum.
pub fn compute_from(
    lumen: &Field3,
    cfg: &GvfConfig,
    iterations: u32,
    warm: Option<&GvfField>,
    sigma_mm: Option<f64>,
) -> GvfField {
    compute_in(
        &mut GvfScratch::default(),
        lumen,
        cfg,
        iterations,
        warm,
        sigma_mm,
    )
}

/// [`compute_from`] in the buffers of `scratch` (the same field, bit for
/// bit, whatever they held).
pub fn compute_in(
    scratch: &mut GvfScratch,
    lumen: &Field3,
    cfg: &GvfConfig,
    iterations: u32,
    warm: Option<&GvfField>,
    sigma_mm: Option<f64>,
) -> GvfField {
    let run = BoxRun {
        lumen,
        cfg,
        iterations,
        warm,
        sigma_mm,
    };
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above), the only thing
        // `compute_from_avx2` requires beyond what the portable build does.
        return unsafe { compute_from_avx2(run, scratch) };
    }
    compute_box(run, scratch)
}

/// The arguments of [`compute_from`], for its compilations.
#[derive(Clone, Copy)]
struct BoxRun<'a> {
    lumen: &'a Field3,
    cfg: &'a GvfConfig,
    iterations: u32,
    warm: Option<&'a GvfField>,
    sigma_mm: Option<f64>,
}

/// [`compute_box`] compiled for AVX2, the edge map, gradients, copies and
/// reductions around the steps too: the same operations in the same order
/// (no fused multiply-add), so bit for bit the same field.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn compute_from_avx2(run: BoxRun, scratch: &mut GvfScratch) -> GvfField {
    compute_box(run, scratch)
}

/// The body of [`compute_from`], inlined into each of its compilations.
#[inline(always)]
fn compute_box(run: BoxRun, scratch: &mut GvfScratch) -> GvfField {
    let BoxRun {
        lumen,
        cfg,
        iterations,
        warm,
        sigma_mm,
    } = run;
    let GvfScratch {
        edge: f,
        g: gp,
        b: bp,
        cur,
        next,
    } = scratch;
    let d = lumen.dims();
    let h = lumen.spacing_mm;
    let copied: Vec<f32>;
    let s = match lumen.data.as_slice() {
        Some(s) => s,
        None => {
            copied = lumen.data.iter().copied().collect();
            &copied
        }
    };
    edge_map(s, d, h, sigma_mm, f);
    // ∇f and |∇f|² straight into the ghosted layout of the iteration (the
    // ghosts of ∇f are 0, so its largest square is the box voxels'; no box
    // voxel's step reads a ghost of either)
    let layout = Ghosted { d };
    let len = layout.len();
    for g in gp.iter_mut() {
        g.resize(len, 0.0);
        layout.zero_ghosts(g);
    }
    gradient_into(f, d, h, gp, |j, k| layout.at(0, j, k));
    bp.resize(len, 0.0);
    for (((b, x), y), z) in bp.iter_mut().zip(&gp[0]).zip(&gp[1]).zip(&gp[2]) {
        *b = x * x + y * y + z * z;
    }
    let bmax = largest(bp) as f64;
    let inv_h2 = [1.0 / (h.x * h.x), 1.0 / (h.y * h.y), 1.0 / (h.z * h.z)];
    let diffusion_bound = 1.0 / (2.0 * cfg.mu * (inv_h2[0] + inv_h2[1] + inv_h2[2]));
    let reaction_bound = if bmax > 0.0 {
        1.0 / bmax
    } else {
        f64::INFINITY
    };
    let dt = cfg.time_step_fraction * diffusion_bound.min(reaction_bound);
    for (c, g) in cur.iter_mut().zip(gp.iter()) {
        c.clear();
        c.extend_from_slice(g);
    }
    if let Some(w) = warm {
        warm_start(cur, lumen, w, |i, j, k| layout.at(i, j, k));
    }
    for c in cur.iter_mut() {
        layout.refresh(c);
    }
    // every element of a step's output is written (the box's planes whole,
    // then the two ghost planes): what `next` held is not read
    for n in next.iter_mut() {
        n.resize(len, 0.0);
    }
    let (mu_dt, cx, cy, cz) = (
        (cfg.mu * dt) as f32,
        inv_h2[0] as f32,
        inv_h2[1] as f32,
        inv_h2[2] as f32,
    );
    let dtf = dt as f32;
    let coef = StepCoefficients {
        mu_dt,
        cx,
        cy,
        cz,
        dt: dtf,
    };
    let (mut cur, mut next) = (cur, next);
    for _ in 0..iterations {
        for comp in 0..3 {
            let input = StepInput {
                u: &cur[comp],
                g: &gp[comp],
                b: bp,
                layout,
            };
            step(input, coef, &mut next[comp]);
        }
        std::mem::swap(&mut cur, &mut next);
    }
    let cur = [0, 1, 2].map(|c| layout.unpad(&cur[c]));
    let max_mag = largest_norm2(&cur).sqrt();
    let shape = (d[2], d[1], d[0]);
    let [cu, cv, cw] = cur;
    let wrap = |data: Vec<f32>| Field3 {
        data: Array3::from_shape_vec(shape, data).expect("shape matches the box"),
        spacing_mm: lumen.spacing_mm,
        origin: lumen.origin,
        study_dims: lumen.study_dims,
    };
    GvfField {
        u: wrap(cu),
        v: wrap(cv),
        w: wrap(cw),
        time_step: dt,
        max_magnitude: max_mag,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::volume::gaussian_blur;

    /// A cylinder along z: V must point away from the axis (radially out)
    /// inside the lumen, and vanish on the axis.
    #[test]
    fn fast_step_equals_reference() {
        for d in [
            [7usize, 5, 4],
            [1, 3, 2],
            [2, 1, 1],
            [2, 3, 3],
            [3, 4, 5],
            [21, 19, 13],
        ] {
            let n = d[0] * d[1] * d[2];
            let f = |s: usize| {
                (0..n)
                    .map(|i| ((i * 37 + s) % 101) as f32 / 50.0 - 1.0)
                    .collect::<Vec<_>>()
            };
            let (u, g, b) = (f(1), f(2), f(3).iter().map(|x| x.abs()).collect::<Vec<_>>());
            let c = StepCoefficients {
                mu_dt: 0.07,
                cx: 2.0,
                cy: 1.5,
                cz: 0.4,
                dt: 0.3,
            };
            // two steps: the first one's ghosts are those the second reads
            let layout = Ghosted { d };
            let (gp, bp) = (layout.pad(&g), layout.pad(&b));
            let (mut fast, mut slow) = (layout.pad(&u), u.clone());
            for _ in 0..2 {
                let input = StepInput {
                    u: &fast,
                    g: &gp,
                    b: &bp,
                    layout,
                };
                let mut next = vec![f32::NAN; layout.len()];
                step(input, c, &mut next);
                fast = next;
                let mut next = vec![0f32; n];
                step_reference((&slow, &g, &b), d, c, &mut next);
                slow = next;
                assert_eq!(layout.unpad(&fast), slow, "dims {d:?}");
            }
        }
    }

    #[test]
    fn lane_maxima_equal_the_plain_folds() {
        // every length up to three rounds of lanes, with NaNs, negatives
        // and ties, against the folds they replace
        for n in 0..27 {
            let v: Vec<f32> = (0..n)
                .map(|i| match i % 7 {
                    3 => f32::NAN,
                    5 => -((i * 13) as f32),
                    _ => ((i * 37) % 11) as f32 / 3.0,
                })
                .collect();
            let plain = v.iter().cloned().fold(0f32, f32::max);
            assert_eq!(largest(&v).to_bits(), plain.to_bits(), "{n} values");
            let w: [Vec<f32>; 3] = [
                v.clone(),
                v.iter().rev().copied().collect(),
                v.iter().map(|x| x * 0.5 - 1.0).collect(),
            ];
            let norm2 = w[0]
                .iter()
                .zip(&w[1])
                .zip(&w[2])
                .map(|((a, b), c)| (*a as f64).powi(2) + (*b as f64).powi(2) + (*c as f64).powi(2))
                .fold(0f64, f64::max);
            assert_eq!(largest_norm2(&w).to_bits(), norm2.to_bits(), "{n} vectors");
        }
    }

    #[test]
    fn fast_gradient_equals_reference() {
        let h = DVec3::new(0.6, 0.55, 1.25);
        for d in [[7usize, 5, 4], [1, 3, 2], [2, 1, 1], [21, 19, 13]] {
            let n = d[0] * d[1] * d[2];
            let f: Vec<f32> = (0..n).map(|i| ((i * 37) % 101) as f32 / 50.0).collect();
            assert_eq!(
                gradient(&f, d, h),
                gradient_reference(&f, d, h),
                "dims {d:?}"
            );
        }
    }

    #[test]
    fn gvf_of_a_cylinder_points_from_axis_to_wall() {
        let sp = DVec3::new(0.5, 0.5, 1.0);
        let (nx, ny, nz) = (32, 32, 8);
        let c = DVec3::new(7.75, 7.75, 0.0);
        let r = 4.0;
        let mut data = Array3::<f32>::zeros((nz, ny, nx));
        for ((k, j, i), v) in data.indexed_iter_mut() {
            let p = DVec3::new(i as f64, j as f64, k as f64) * sp;
            if ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt() <= r {
                *v = 1.0;
            }
        }
        gaussian_blur(&mut data, sp, 0.5);
        let f = Field3 {
            data,
            spacing_mm: sp,
            origin: [0, 0, 0],
            study_dims: [nx, ny, nz],
        };
        let g = compute(
            &f,
            &GvfConfig {
                mu: 0.2,
                iterations: 80,
                warm_iterations: 12,
                time_step_fraction: 0.9,
            },
        );
        for ang in 0..8 {
            let a = ang as f64 * std::f64::consts::FRAC_PI_4;
            let dir = DVec3::new(a.cos(), a.sin(), 0.0);
            let p = c + dir * 2.0 + DVec3::Z * 3.0;
            let v = g.external_force(p);
            assert!(v.dot(dir) > 0.0, "V at {p} = {v} not outward");
            assert!(v.z.abs() < 0.2 * v.length());
        }
        let on_axis = g.external_force(c + DVec3::Z * 3.0).length();
        let off_axis = g.external_force(c + DVec3::new(2.0, 0.0, 3.0)).length();
        assert!(on_axis < 0.1 * off_axis, "{on_axis} vs {off_axis}");
    }

    /// The warm start copies the previous box's field voxel for voxel where
    /// the two boxes overlap, whichever way along each axis the new box is
    /// shifted (and partly outside the old one), and leaves the rest of
    /// the new box as it was: each value names its own study voxel.
    #[test]
    fn warm_start_copies_exactly_the_overlap_of_boxes_shifted_on_every_axis() {
        let study = [40, 40, 40];
        let named = |i: usize, j: usize, k: usize, comp: usize| {
            (comp * 100_000 + (k * 40 + j) * 40 + i) as f32
        };
        let field = |origin: [usize; 3], d: [usize; 3], comp: usize| Field3 {
            data: Array3::from_shape_fn((d[2], d[1], d[0]), |(k, j, i)| {
                named(origin[0] + i, origin[1] + j, origin[2] + k, comp)
            }),
            spacing_mm: DVec3::ONE,
            origin,
            study_dims: study,
        };
        let old = ([10, 12, 8], [9, 7, 6]);
        let warm = GvfField {
            u: field(old.0, old.1, 0),
            v: field(old.0, old.1, 1),
            w: field(old.0, old.1, 2),
            time_step: 0.1,
            max_magnitude: 1.0,
        };
        // the old box spans x 10..19, y 12..19, z 8..14; the new one (8 ×
        // 6 × 5) lies before it on some axes and past it on others, on it,
        // and away; the overlap counted by hand, times three components
        for (origin, overlap) in [
            ([7, 14, 10], 3 * 5 * 5 * 4),
            ([13, 9, 5], 3 * 6 * 3 * 2),
            ([10, 12, 8], 3 * 8 * 6 * 5),
            ([15, 16, 11], 3 * 4 * 3 * 3),
            ([30, 30, 30], 0),
        ] {
            let d = [8, 6, 5];
            let lumen = Field3 {
                data: Array3::zeros((d[2], d[1], d[0])),
                spacing_mm: DVec3::ONE,
                origin,
                study_dims: study,
            };
            let before = -1.0f32;
            // into the ghosted layout the iteration uses
            let layout = Ghosted { d };
            let mut cur = [0, 1, 2].map(|_| vec![before; layout.len()]);
            warm_start(&mut cur, &lumen, &warm, |i, j, k| layout.at(i, j, k));
            let mut copied = 0;
            for (comp, c) in cur.iter().enumerate() {
                for k in 0..d[2] {
                    for j in 0..d[1] {
                        for i in 0..d[0] {
                            let g = [origin[0] + i, origin[1] + j, origin[2] + k];
                            let inside =
                                (0..3).all(|a| g[a] >= old.0[a] && g[a] < old.0[a] + old.1[a]);
                            let want = if inside {
                                named(g[0], g[1], g[2], comp)
                            } else {
                                before
                            };
                            assert_eq!(
                                c[layout.at(i, j, k)],
                                want,
                                "box at {origin:?}, voxel {g:?}"
                            );
                            copied += usize::from(inside);
                        }
                    }
                }
            }
            assert_eq!(copied, overlap, "box at {origin:?}");
        }
    }

    /// A 21 × 19 × 13 study (spacing `sp`) holding an off-centre
    /// ellipsoid of semi-axes 4, 3 and √30 mm as 1, the rest 0: rows no
    /// multiple of the eight lanes.
    fn ellipsoid_mask(sp: DVec3) -> Array3<f32> {
        let (nx, ny, nz) = (21, 19, 13);
        let mut full = Array3::<f32>::zeros((nz, ny, nx));
        for ((k, j, i), v) in full.indexed_iter_mut() {
            let p = DVec3::new(i as f64 - 9.3, j as f64 - 8.1, k as f64 - 5.7) * sp;
            *v = (p.x * p.x / 16.0 + p.y * p.y / 9.0 + p.z * p.z / 30.0 <= 1.0) as u8 as f32;
        }
        full
    }

    /// Slices `k0..k0 + n` of the study `full` (spacing `sp`), as a box.
    fn slab(full: &Array3<f32>, sp: DVec3, k0: usize, n: usize) -> Field3 {
        let (_, ny, nx) = full.dim();
        sub_box(full, sp, [0, 0, k0], [nx, ny, n])
    }

    /// The box of `n` voxels (x, y, z) from voxel `lo` of the study `full`
    /// (spacing `sp`).
    fn sub_box(full: &Array3<f32>, sp: DVec3, lo: [usize; 3], n: [usize; 3]) -> Field3 {
        let (nz, ny, nx) = full.dim();
        let [i0, j0, k0] = lo;
        Field3 {
            data: full
                .slice(ndarray::s![k0..k0 + n[2], j0..j0 + n[1], i0..i0 + n[0]])
                .to_owned(),
            spacing_mm: sp,
            origin: lo,
            study_dims: [nx, ny, nz],
        }
    }

    /// The AVX2 compilation of the box (where the CPU has it) against the
    /// baseline one, bit for bit, cold and warm, on boxes whose rows are
    /// no multiple of the eight lanes.
    #[test]
    fn the_avx2_box_is_the_portable_box() {
        let sp = DVec3::new(0.6, 0.7, 1.1);
        let mut full = ellipsoid_mask(sp);
        gaussian_blur(&mut full, sp, 0.6);
        let field = |k0: usize, n: usize| slab(&full, sp, k0, n);
        let cfg = GvfConfig {
            mu: 0.2,
            iterations: 40,
            warm_iterations: 8,
            time_step_fraction: 0.9,
        };
        let (a, b) = (field(0, 11), field(2, 11));
        let cold = compute_from(&a, &cfg, 40, None, Some(0.6));
        let runs = [(&a, 40, None), (&b, 8, Some(&cold))];
        for (lumen, iterations, warm) in runs {
            let run = BoxRun {
                lumen,
                cfg: &cfg,
                iterations,
                warm,
                sigma_mm: Some(0.6),
            };
            let (dispatched, portable) = (
                compute_from(lumen, &cfg, iterations, warm, Some(0.6)),
                compute_box(run, &mut GvfScratch::default()),
            );
            for (x, y) in [
                (&dispatched.u, &portable.u),
                (&dispatched.v, &portable.v),
                (&dispatched.w, &portable.w),
            ] {
                let bits = |f: &Field3| f.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(x), bits(y), "{iterations} iterations");
            }
            assert_eq!(dispatched.time_step.to_bits(), portable.time_step.to_bits());
            assert_eq!(
                dispatched.max_magnitude.to_bits(),
                portable.max_magnitude.to_bits()
            );
        }
    }

    /// One scratch through boxes of several sizes and fields, warm and
    /// cold, gives each box the field fresh buffers give, bit for bit:
    /// what the buffers held before is never read.
    #[test]
    fn a_reused_scratch_gives_what_fresh_buffers_give() {
        let sp = DVec3::new(0.6, 0.7, 1.1);
        let mut full = ellipsoid_mask(sp);
        // unblurred: a sharper edge map, whose gradients left in the
        // buffers exceed the blurred boxes' own (and a small μ, so that
        // the largest |∇f|² sets the time step)
        let sharp = full.clone();
        gaussian_blur(&mut full, sp, 0.6);
        let cfg = GvfConfig {
            mu: 0.02,
            iterations: 30,
            warm_iterations: 8,
            time_step_fraction: 0.9,
        };
        let mut scratch = GvfScratch::default();
        let mut last: Option<GvfField> = None;
        let bits = |g: &GvfField| {
            [&g.u, &g.v, &g.w].map(|f| f.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        };
        // largest first, so that later boxes run in buffers holding more;
        // each of another size on every axis (as the tracker's boxes are),
        // so that the ghosts of one layout are voxels of the last one
        for (lo, n, study) in [
            ([0, 0, 0], [21, 19, 13], &sharp),
            ([3, 2, 2], [12, 15, 7], &full),
            ([1, 4, 1], [19, 9, 11], &full),
            ([5, 1, 3], [9, 17, 5], &sharp),
            ([0, 0, 0], [21, 19, 13], &full),
        ] {
            let lumen = sub_box(study, sp, lo, n);
            let iterations = if last.is_some() { 8 } else { 30 };
            let fresh = compute_from(&lumen, &cfg, iterations, last.as_ref(), Some(0.6));
            let reused = compute_in(
                &mut scratch,
                &lumen,
                &cfg,
                iterations,
                last.as_ref(),
                Some(0.6),
            );
            assert_eq!(bits(&fresh), bits(&reused), "box {n:?} at {lo:?}");
            assert_eq!(fresh.time_step.to_bits(), reused.time_step.to_bits());
            assert!(fresh.max_magnitude > 0.0);
            last = Some(reused);
        }
    }

    /// A box shifted along the tube, warm-started from the previous box,
    /// agrees with a cold computation after a few iterations.
    #[test]
    fn warm_start_from_a_shifted_box_matches_a_cold_start() {
        let sp = DVec3::new(0.5, 0.5, 1.0);
        let (nx, ny, nz) = (28, 28, 14);
        let c = DVec3::new(6.75, 6.75, 0.0);
        let mut full = Array3::<f32>::zeros((nz, ny, nx));
        for ((k, j, i), v) in full.indexed_iter_mut() {
            let p = DVec3::new(i as f64, j as f64, k as f64) * sp;
            *v = (((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt() <= 4.0) as u8 as f32;
        }
        gaussian_blur(&mut full, sp, 0.5);
        let boxed = |k0: usize| slab(&full, sp, k0, 8);
        let cfg = GvfConfig {
            mu: 0.2,
            iterations: 80,
            warm_iterations: 12,
            time_step_fraction: 0.9,
        };
        let a = compute_from(&boxed(0), &cfg, 80, None, Some(0.5));
        let cold = compute_from(&boxed(3), &cfg, 80, None, Some(0.5));
        let warm = compute_from(&boxed(3), &cfg, 12, Some(&a), Some(0.5));
        for r in [1.0, 2.0, 3.0] {
            let p = c + DVec3::new(r, 0.0, 6.0);
            let (vc, vw) = (cold.external_force(p), warm.external_force(p));
            assert!(
                (vc - vw).length() < 0.1 * vc.length(),
                "r {r}: cold {vc} warm {vw}"
            );
        }
    }
}
