//! Sparse linear systems in the finite-volume mesh's own layout (as
//! OpenFOAM's `lduMatrix`): a diagonal per cell and two coefficients per
//! internal face, and the two solvers the flow needs — Gauss–Seidel sweeps
//! for the diagonally dominant momentum equations, and conjugate gradients
//! preconditioned by the diagonal incomplete Cholesky factorisation for the
//! symmetric pressure equation.

// Face and cell loops index several parallel arrays by the same number.
#![allow(clippy::needless_range_loop)]

/// `A x = b` over the cells of a mesh. Row `P`:
/// `diag[P] x[P] + Σ upper[f] x[neighbour[f]] (faces f owned by P)
///  + Σ lower[f] x[owner[f]] (faces f whose neighbour is P) = b[P]`.
#[derive(Debug, Clone)]
pub struct FaceMatrix {
    pub diag: Vec<f64>,
    /// Per internal face: the coefficient of the neighbour in the owner's row.
    pub upper: Vec<f64>,
    /// Per internal face: the coefficient of the owner in the neighbour's row.
    pub lower: Vec<f64>,
}

/// The faces of each cell, for row-wise sweeps: `faces[start[c]..start[c + 1]]`
/// are (face, other cell, whether the cell owns the face).
#[derive(Debug, Clone)]
pub struct CellFaces {
    start: Vec<usize>,
    faces: Vec<(u32, u32, bool)>,
}

impl CellFaces {
    /// From the internal faces' owners and neighbours (faces ordered by
    /// owner, as the mesh stores them).
    pub fn new(cells: usize, owner: &[u32], neighbour: &[u32]) -> Self {
        let mut count = vec![0usize; cells + 1];
        for (&o, &n) in owner.iter().zip(neighbour) {
            count[o as usize + 1] += 1;
            count[n as usize + 1] += 1;
        }
        for c in 0..cells {
            count[c + 1] += count[c];
        }
        let mut next = count.clone();
        let mut faces = vec![(0, 0, false); count[cells]];
        for (f, (&o, &n)) in owner.iter().zip(neighbour).enumerate() {
            faces[next[o as usize]] = (f as u32, n, true);
            next[o as usize] += 1;
            faces[next[n as usize]] = (f as u32, o, false);
            next[n as usize] += 1;
        }
        CellFaces {
            start: count,
            faces,
        }
    }

    fn of(&self, c: usize) -> &[(u32, u32, bool)] {
        &self.faces[self.start[c]..self.start[c + 1]]
    }
}

impl FaceMatrix {
    /// A zero matrix of `cells` rows and `faces` internal faces.
    pub fn zeros(cells: usize, faces: usize) -> Self {
        FaceMatrix {
            diag: vec![0.0; cells],
            upper: vec![0.0; faces],
            lower: vec![0.0; faces],
        }
    }

    /// `A x` into `out`.
    pub fn multiply(&self, owner: &[u32], neighbour: &[u32], x: &[f64], out: &mut [f64]) {
        for (o, (d, xi)) in out.iter_mut().zip(self.diag.iter().zip(x)) {
            *o = d * xi;
        }
        for f in 0..self.upper.len() {
            let (p, n) = (owner[f] as usize, neighbour[f] as usize);
            out[p] += self.upper[f] * x[n];
            out[n] += self.lower[f] * x[p];
        }
    }

    /// `Σ |b − A x|`: the absolute residual (`ax`: scratch of a row per
    /// cell).
    pub fn residual_sum(
        &self,
        owner: &[u32],
        neighbour: &[u32],
        x: &[f64],
        b: &[f64],
        ax: &mut [f64],
    ) -> f64 {
        self.multiply(owner, neighbour, x, ax);
        ax.iter().zip(b).map(|(a, b)| (b - a).abs()).sum()
    }

    /// `sweeps` symmetric Gauss–Seidel sweeps (forward then backward) on
    /// `x`, in place.
    pub fn gauss_seidel(&self, rows: &CellFaces, x: &mut [f64], b: &[f64], sweeps: usize) {
        let row = |c: usize, x: &[f64]| -> f64 {
            let mut s = b[c];
            for &(f, other, owns) in rows.of(c) {
                let a = if owns {
                    self.upper[f as usize]
                } else {
                    self.lower[f as usize]
                };
                s -= a * x[other as usize];
            }
            s / self.diag[c]
        };
        for _ in 0..sweeps {
            for c in 0..x.len() {
                x[c] = row(c, x);
            }
            for c in (0..x.len()).rev() {
                x[c] = row(c, x);
            }
        }
    }

    /// Solves a symmetric positive definite system (`upper == lower`) by
    /// conjugate gradients preconditioned with the diagonal incomplete
    /// Cholesky factorisation, from `x`, until the residual's sum of
    /// magnitudes falls to `rel_tol` times its start (or `abs_tol`), at most
    /// `max_iter` iterations. Returns the iterations done.
    pub fn solve_pcg(
        &self,
        owner: &[u32],
        neighbour: &[u32],
        x: &mut [f64],
        b: &[f64],
        (rel_tol, abs_tol, max_iter): (f64, f64, usize),
    ) -> usize {
        let n = x.len();
        // dynamic allocation: the factor and four vectors, once per solve
        let r_d = self.dic_factor(owner, neighbour);
        let mut r = vec![0.0; n];
        self.multiply(owner, neighbour, x, &mut r);
        for (ri, bi) in r.iter_mut().zip(b) {
            *ri = bi - *ri;
        }
        let r0: f64 = r.iter().map(|v| v.abs()).sum();
        if r0 <= abs_tol {
            return 0;
        }
        let (mut z, mut p, mut q) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut rz_old = 0.0;
        for it in 1..=max_iter {
            self.dic_precondition(owner, neighbour, &r_d, &r, &mut z);
            let rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
            if it == 1 {
                p.copy_from_slice(&z);
            } else {
                let beta = rz / rz_old;
                for (pi, zi) in p.iter_mut().zip(&z) {
                    *pi = zi + beta * *pi;
                }
            }
            rz_old = rz;
            self.multiply(owner, neighbour, &p, &mut q);
            let pq: f64 = p.iter().zip(&q).map(|(a, b)| a * b).sum();
            if pq <= 0.0 || !pq.is_finite() {
                return it;
            }
            let alpha = rz / pq;
            let mut res = 0.0;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
                res += r[i].abs();
            }
            if res <= rel_tol * r0 || res <= abs_tol {
                return it;
            }
        }
        max_iter
    }

    /// The reciprocal diagonal of the DIC factorisation (faces in the
    /// upper-triangular order: owner < neighbour, sorted by owner).
    fn dic_factor(&self, owner: &[u32], neighbour: &[u32]) -> Vec<f64> {
        let mut r_d = self.diag.clone();
        for f in 0..self.upper.len() {
            let (l, u) = (owner[f] as usize, neighbour[f] as usize);
            r_d[u] -= self.upper[f] * self.upper[f] / r_d[l];
        }
        r_d.iter().map(|d| 1.0 / d).collect()
    }

    /// `z = M⁻¹ r` for the DIC preconditioner `M`.
    fn dic_precondition(
        &self,
        owner: &[u32],
        neighbour: &[u32],
        r_d: &[f64],
        r: &[f64],
        z: &mut [f64],
    ) {
        for i in 0..r.len() {
            z[i] = r_d[i] * r[i];
        }
        for f in 0..self.upper.len() {
            let (l, u) = (owner[f] as usize, neighbour[f] as usize);
            z[u] -= r_d[u] * self.upper[f] * z[l];
        }
        for f in (0..self.upper.len()).rev() {
            let (l, u) = (owner[f] as usize, neighbour[f] as usize);
            z[l] -= r_d[l] * self.upper[f] * z[u];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 1-D Laplacian on `n` cells with a Dirichlet end: a chain of
    /// faces (c, c+1), SPD.
    fn chain(n: usize) -> (FaceMatrix, Vec<u32>, Vec<u32>) {
        let owner: Vec<u32> = (0..n as u32 - 1).collect();
        let neighbour: Vec<u32> = (1..n as u32).collect();
        let mut a = FaceMatrix::zeros(n, n - 1);
        for f in 0..n - 1 {
            a.upper[f] = -1.0;
            a.lower[f] = -1.0;
            a.diag[f] += 1.0;
            a.diag[f + 1] += 1.0;
        }
        a.diag[n - 1] += 1.0; // the Dirichlet end
        (a, owner, neighbour)
    }

    /// Both solvers against the exact solution of a system whose answer
    /// the test knows: `x_c = c²` gives `b = A x`.
    #[test]
    fn pcg_and_gauss_seidel_solve_a_known_system() {
        let n = 60;
        let (a, o, nb) = chain(n);
        let want: Vec<f64> = (0..n).map(|c| (c * c) as f64).collect();
        let mut b = vec![0.0; n];
        a.multiply(&o, &nb, &want, &mut b);
        let mut x = vec![0.0; n];
        let it = a.solve_pcg(&o, &nb, &mut x, &b, (1e-14, 0.0, 500));
        assert!(it <= n + 5, "{it} iterations");
        for (g, w) in x.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6 * want[n - 1], "{g} vs {w}");
        }
        // a diagonally dominant system by Gauss–Seidel
        let mut d = a.clone();
        d.diag.iter_mut().for_each(|v| *v += 4.0);
        d.multiply(&o, &nb, &want, &mut b);
        let rows = CellFaces::new(n, &o, &nb);
        let mut x = vec![0.0; n];
        d.gauss_seidel(&rows, &mut x, &b, 40);
        for (g, w) in x.iter().zip(&want) {
            assert!((g - w).abs() < 1e-8 * want[n - 1], "{g} vs {w}");
        }
        assert!(d.residual_sum(&o, &nb, &x, &b, &mut vec![0.0; n]) < 1e-6);
    }
}
