//! Undirected communication graphs: the fixed underlying topology of thesis Secs. 4.2.2 and
//! 4.3.4.1 (a_ij of eq. 4.33), its generators and its algebraic connectivity λ2.

use nalgebra::DMatrix;
use rand::Rng;
use rand::seq::SliceRandom;

/// An undirected simple graph on `n` nodes, stored as sorted adjacency lists.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Graph {
    adj: Vec<Vec<u32>>,
}

/// An edge names a node that does not exist, or joins a node to itself.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("edge ({a}, {b}) is invalid for a graph of {n} nodes: {why}")]
pub struct EdgeError {
    pub a: u32,
    pub b: u32,
    pub n: usize,
    pub why: &'static str,
}

impl Graph {
    /// A graph from an edge list; duplicate edges are merged.
    pub fn from_edges(n: usize, edges: &[(u32, u32)]) -> Result<Self, EdgeError> {
        let mut adj = vec![Vec::new(); n];
        for &(a, b) in edges {
            if a as usize >= n || b as usize >= n {
                return Err(EdgeError {
                    a,
                    b,
                    n,
                    why: "node out of range",
                });
            }
            if a == b {
                return Err(EdgeError {
                    a,
                    b,
                    n,
                    why: "self-loop",
                });
            }
            adj[a as usize].push(b);
            adj[b as usize].push(a);
        }
        for l in &mut adj {
            l.sort_unstable();
            l.dedup();
        }
        Ok(Self { adj })
    }

    /// The ring 0–1–…–(n−1)–0.
    pub fn ring(n: usize) -> Self {
        let mut edges = Vec::new();
        if n == 2 {
            edges.push((0, 1));
        } else if n > 2 {
            for i in 0..n as u32 {
                edges.push((i, (i + 1) % n as u32));
            }
        }
        Self::from_edges(n, &edges).expect("ring edges are valid")
    }

    /// A random connected graph: a uniformly shuffled random recursive tree (every node joins a
    /// random earlier node), plus each remaining pair with probability `extra_edge_p`.
    /// The tree guarantees connectivity whatever `extra_edge_p` is.
    pub fn random_connected<R: Rng>(n: usize, extra_edge_p: f64, rng: &mut R) -> Self {
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.shuffle(rng);
        let mut edges = Vec::new();
        for k in 1..n {
            let parent = order[rng.random_range(0..k)];
            edges.push((order[k], parent));
        }
        if extra_edge_p > 0.0 {
            for a in 0..n as u32 {
                for b in (a + 1)..n as u32 {
                    if rng.random::<f64>() < extra_edge_p {
                        edges.push((a, b));
                    }
                }
            }
        }
        Self::from_edges(n, &edges).expect("generated edges are valid")
    }

    pub fn len(&self) -> usize {
        self.adj.len()
    }

    pub fn is_empty(&self) -> bool {
        self.adj.is_empty()
    }

    /// Neighbours of `i`, ascending.
    pub fn neighbors(&self, i: usize) -> &[u32] {
        &self.adj[i]
    }

    /// Undirected edges (a < b), in order.
    pub fn edges(&self) -> Vec<(u32, u32)> {
        let mut e = Vec::new();
        for (a, l) in self.adj.iter().enumerate() {
            for &b in l {
                if (a as u32) < b {
                    e.push((a as u32, b));
                }
            }
        }
        e
    }

    pub fn max_degree(&self) -> usize {
        self.adj.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Number of connected components (breadth-first search).
    pub fn components(&self) -> usize {
        let n = self.adj.len();
        let mut seen = vec![false; n];
        let mut count = 0;
        let mut queue = Vec::new();
        for s in 0..n {
            if seen[s] {
                continue;
            }
            count += 1;
            seen[s] = true;
            queue.push(s);
            while let Some(u) = queue.pop() {
                for &v in &self.adj[u] {
                    if !seen[v as usize] {
                        seen[v as usize] = true;
                        queue.push(v as usize);
                    }
                }
            }
        }
        count
    }

    pub fn is_connected(&self) -> bool {
        self.components() <= 1
    }

    /// λ2, the second-smallest eigenvalue of the graph Laplacian L = D − A (Fiedler's algebraic
    /// connectivity): positive iff the graph is connected. O(n³); meant for scenario checks.
    pub fn algebraic_connectivity(&self) -> f64 {
        if self.adj.len() < 2 {
            return 0.0;
        }
        self.laplacian_spectrum()[1].max(0.0)
    }

    /// λ_max of the graph Laplacian: exact (O(n³)) up to [`Self::EXACT_SPECTRUM_UP_TO`] nodes,
    /// above that the Anderson–Morley bound max over edges (i, j) of d_i + d_j (an upper
    /// bound; 0 for a graph without edges). What a stepped consensus's stability depends on.
    pub fn laplacian_lambda_max(&self) -> f64 {
        if self.adj.len() <= Self::EXACT_SPECTRUM_UP_TO {
            return self
                .laplacian_spectrum()
                .last()
                .copied()
                .unwrap_or(0.0)
                .max(0.0);
        }
        self.edges()
            .iter()
            .map(|&(a, b)| (self.adj[a as usize].len() + self.adj[b as usize].len()) as f64)
            .fold(0.0, f64::max)
    }

    /// Graphs up to this many nodes get an exact Laplacian spectrum.
    pub const EXACT_SPECTRUM_UP_TO: usize = 400;

    /// The Laplacian's eigenvalues, ascending.
    fn laplacian_spectrum(&self) -> Vec<f64> {
        let n = self.adj.len();
        let mut l = DMatrix::<f64>::zeros(n, n);
        for (i, nb) in self.adj.iter().enumerate() {
            l[(i, i)] = nb.len() as f64;
            for &j in nb {
                l[(i, j as usize)] = -1.0;
            }
        }
        let mut ev: Vec<f64> = l.symmetric_eigen().eigenvalues.iter().copied().collect();
        ev.sort_by(f64::total_cmp);
        ev
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_max_of_a_ring_a_complete_graph_and_the_bound_of_a_large_ring() {
        // ring C_n: eigenvalues 2 − 2cos(2πk/n), λ_max = 4 for even n
        assert!((Graph::ring(8).laplacian_lambda_max() - 4.0).abs() < 1e-9);
        // complete graph K_n: λ_max = n
        let n = 6u32;
        let edges: Vec<(u32, u32)> = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .collect();
        let k6 = Graph::from_edges(n as usize, &edges).unwrap();
        assert!((k6.laplacian_lambda_max() - 6.0).abs() < 1e-9);
        // above the exact size: Anderson–Morley gives d_i + d_j = 4 on a ring, which is tight
        assert_eq!(Graph::ring(1000).laplacian_lambda_max(), 4.0);
        assert_eq!(
            Graph::from_edges(3, &[]).unwrap().laplacian_lambda_max(),
            0.0
        );
    }
    use crate::rng::scenario_rng;

    #[test]
    fn ring_lambda2_matches_closed_form() {
        // λ2 of the cycle C_n is 2 − 2cos(2π/n)
        for n in [3usize, 5, 8, 24] {
            let g = Graph::ring(n);
            let exact = 2.0 - 2.0 * (2.0 * std::f64::consts::PI / n as f64).cos();
            assert!((g.algebraic_connectivity() - exact).abs() < 1e-9, "n = {n}");
            assert_eq!(g.max_degree(), 2);
        }
    }

    #[test]
    fn disconnected_graph_has_zero_lambda2() {
        let g = Graph::from_edges(4, &[(0, 1), (2, 3)]).unwrap();
        assert_eq!(g.components(), 2);
        assert!(g.algebraic_connectivity() < 1e-9);
    }

    #[test]
    fn random_connected_is_connected_and_seeded() {
        for seed in 0..20 {
            let g = Graph::random_connected(30, 0.0, &mut scenario_rng(seed, 1));
            assert!(g.is_connected());
            assert_eq!(g.edges().len(), 29, "a tree has n − 1 edges");
            let h = Graph::random_connected(30, 0.0, &mut scenario_rng(seed, 1));
            assert_eq!(g, h);
        }
    }

    #[test]
    fn bad_edges_are_rejected() {
        assert!(Graph::from_edges(3, &[(0, 3)]).is_err());
        assert!(Graph::from_edges(3, &[(1, 1)]).is_err());
    }
}
