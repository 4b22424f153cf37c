//! The small dense linear algebra of the truncated SVDs (the DFMF writer's and the PCA-K
//! baseline's, `model/pca.rs`), in f64 and in our own code (no LAPACK): Gaussian test matrices,
//! column orthonormalisation, a symmetric eigensolver and the randomized range finder that
//! strings them together.
//!
//! Both SVDs are the randomized range finder of Halko, Martinsson and Tropp (2011) with power
//! iterations ([`range_finder`]); it only needs products with the big matrix (streamed from the
//! source, or from a matrix in memory) plus these pieces on matrices with p <= K + oversampling
//! columns. Rejected: a Gram matrix of the rows (22,801^2 for UBO2014, 4 GB in f64) and Lanczos
//! (many more passes over a source that may be expensive to evaluate).

/// A seeded source of standard normal numbers (SplitMix64 + Box-Muller): deterministic on
/// every platform, no wall-clock randomness.
pub struct Gaussian {
    state: u64,
    spare: Option<f64>,
}

impl Gaussian {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed ^ 0x9E37_79B9_7F4A_7C15, spare: None }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    /// One standard normal number.
    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let t = std::f64::consts::TAU * self.uniform();
        self.spare = Some(r * t.sin());
        r * t.cos()
    }
}

/// The p x p Gram matrix Z^T Z of a row-major rows x p matrix `z`, summed row by row: for a
/// randomized SVD's B^T = A^T Q it is B B^T, whose eigenvectors give B's singular vectors.
pub fn gram(z: &[f64], p: usize) -> Vec<f64> {
    let mut g = vec![0.0; p * p];
    for zr in z.chunks_exact(p) {
        for i in 0..p {
            for j in 0..p {
                g[i * p + j] += zr[i] * zr[j];
            }
        }
    }
    g
}

/// Orthonormalises the `p` columns of the row-major `n x p` matrix `a` in place: classical
/// Gram-Schmidt run twice per column (CGS2, as stable as modified Gram-Schmidt and it walks the
/// rows contiguously). A column that is (numerically) dependent on the previous ones becomes
/// zero, so a rank-deficient input gives zero singular values rather than noise.
pub fn orthonormalize_columns(a: &mut [f64], n: usize, p: usize) {
    assert_eq!(a.len(), n * p, "invariant: n x p matrix");
    let norm = |a: &[f64], j: usize| a.chunks_exact(p).map(|row| row[j] * row[j]).sum::<f64>().sqrt();
    let scale = (0..p).map(|j| norm(a, j)).fold(0.0, f64::max);
    let mut d = vec![0.0; p];
    for j in 0..p {
        let original = norm(a, j);
        for _ in 0..2 {
            d[..j].iter_mut().for_each(|x| *x = 0.0);
            for row in a.chunks_exact(p) {
                let x = row[j];
                for (di, ri) in d[..j].iter_mut().zip(&row[..j]) {
                    *di += ri * x;
                }
            }
            for row in a.chunks_exact_mut(p) {
                let s: f64 = d[..j].iter().zip(&row[..j]).map(|(di, ri)| di * ri).sum();
                row[j] -= s;
            }
        }
        let nj = norm(a, j);
        let dependent = nj == 0.0 || nj <= 1e-10 * original || nj <= 1e-14 * scale;
        for row in a.chunks_exact_mut(p) {
            row[j] = if dependent { 0.0 } else { row[j] / nj };
        }
    }
}

/// Per channel, a row-major matrix of f64 ([`range_finder`]'s inputs and outputs).
pub type Channels = Vec<Vec<f64>>;

/// The randomized range finder with `power_iterations` power iterations, for several n x m
/// matrices A_c at once (the colour channels, one pass over the source for all of them), each
/// known only through its products: `times(X)` gives every A_c X_c (X_c: m x p, row-major) and
/// `transposed_times(Y)` every A_c^T Y_c (Y_c: n x p). Starts from `omega` (the Gaussian X_c)
/// and returns (Q, Z): each Q_c n x p with orthonormal columns spanning A_c's dominant range
/// (Q = orth(A omega), then Q = orth(A orth(A^T Q)) per iteration), and Z_c = A_c^T Q_c
/// (m x p), from whose Gram matrix ([`gram`], [`symmetric_eigen`]) the truncated SVD follows.
pub fn range_finder<E>(
    omega: &[Vec<f64>],
    (n, m, p): (usize, usize, usize),
    power_iterations: u32,
    mut times: impl FnMut(&[Vec<f64>]) -> Result<Channels, E>,
    mut transposed_times: impl FnMut(&[Vec<f64>]) -> Result<Channels, E>,
) -> Result<(Channels, Channels), E> {
    let orth = |a: &mut Channels, rows: usize| a.iter_mut().for_each(|c| orthonormalize_columns(c, rows, p));
    let mut q = times(omega)?;
    orth(&mut q, n);
    for _ in 0..power_iterations {
        let mut z = transposed_times(&q)?;
        orth(&mut z, m);
        q = times(&z)?;
        orth(&mut q, n);
    }
    let z = transposed_times(&q)?;
    Ok((q, z))
}

/// Eigen-decomposition of the symmetric row-major `p x p` matrix `a` by cyclic Jacobi rotations.
/// Returns the eigenvalues in decreasing order and the matching eigenvectors as the columns of
/// a row-major `p x p` matrix.
pub fn symmetric_eigen(a: &[f64], p: usize) -> (Vec<f64>, Vec<f64>) {
    assert_eq!(a.len(), p * p, "invariant: p x p matrix");
    let mut m = a.to_vec();
    let mut v = vec![0.0; p * p];
    for i in 0..p {
        v[i * p + i] = 1.0;
    }
    let total: f64 = m.iter().map(|x| x * x).sum();
    for _sweep in 0..100 {
        let off: f64 = (0..p)
            .flat_map(|i| (0..p).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * p + j].powi(2))
            .sum();
        if off <= 1e-30 * total || off == 0.0 {
            break;
        }
        for i in 0..p {
            for j in i + 1..p {
                let aij = m[i * p + j];
                if aij == 0.0 {
                    continue;
                }
                let (aii, ajj) = (m[i * p + i], m[j * p + j]);
                let theta = (ajj - aii) / (2.0 * aij);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..p {
                    let (mki, mkj) = (m[k * p + i], m[k * p + j]);
                    m[k * p + i] = c * mki - s * mkj;
                    m[k * p + j] = s * mki + c * mkj;
                }
                for k in 0..p {
                    let (mik, mjk) = (m[i * p + k], m[j * p + k]);
                    m[i * p + k] = c * mik - s * mjk;
                    m[j * p + k] = s * mik + c * mjk;
                }
                for k in 0..p {
                    let (vki, vkj) = (v[k * p + i], v[k * p + j]);
                    v[k * p + i] = c * vki - s * vkj;
                    v[k * p + j] = s * vki + c * vkj;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..p).collect();
    order.sort_by(|&a, &b| m[b * p + b].total_cmp(&m[a * p + a]));
    let values = order.iter().map(|&i| m[i * p + i]).collect();
    let mut vectors = vec![0.0; p * p];
    for (new, &old) in order.iter().enumerate() {
        for k in 0..p {
            vectors[k * p + new] = v[k * p + old];
        }
    }
    (values, vectors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_moments() {
        let mut g = Gaussian::new(3);
        let xs: Vec<f64> = (0..20000).map(|_| g.sample()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }

    #[test]
    fn orthonormal_columns_and_dependent_ones_vanish() {
        let (n, p) = (7, 4);
        let mut g = Gaussian::new(1);
        let mut a: Vec<f64> = (0..n * p).map(|_| g.sample()).collect();
        for r in 0..n {
            a[r * p + 2] = 2.0 * a[r * p] - a[r * p + 1]; // dependent
        }
        orthonormalize_columns(&mut a, n, p);
        for i in 0..p {
            for j in 0..p {
                let d: f64 = (0..n).map(|r| a[r * p + i] * a[r * p + j]).sum();
                let want = if i == j && i != 2 { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-12, "({i},{j}) = {d}");
            }
        }
    }

    #[test]
    fn eigen_of_known_matrix() {
        // [[2, 1], [1, 2]]: eigenvalues 3, 1.
        let (vals, vecs) = symmetric_eigen(&[2.0, 1.0, 1.0, 2.0], 2);
        assert!((vals[0] - 3.0).abs() < 1e-12 && (vals[1] - 1.0).abs() < 1e-12);
        assert!((vecs[0].abs() - 0.5f64.sqrt()).abs() < 1e-12);
        // A random symmetric 6x6: A v = lambda v.
        let p = 6;
        let mut g = Gaussian::new(9);
        let b: Vec<f64> = (0..p * p).map(|_| g.sample()).collect();
        let a: Vec<f64> = (0..p * p).map(|i| b[i] + b[(i % p) * p + i / p]).collect();
        let (vals, vecs) = symmetric_eigen(&a, p);
        for j in 0..p {
            for i in 0..p {
                let av: f64 = (0..p).map(|k| a[i * p + k] * vecs[k * p + j]).sum();
                assert!((av - vals[j] * vecs[i * p + j]).abs() < 1e-10);
            }
        }
        assert!(vals.windows(2).all(|w| w[0] >= w[1]));
    }
}
