//! Contact friction at the repulsion's contacts: **beyond the paper** (SPEC.md §3 and the paper
//! describe a normal repulsion only), off unless a scene has `[capsules.friction]`.
//!
//! Why it exists: a frictionless two-capsule arch across an opening 1 < D/d < 2 wide is an
//! unstable equilibrium (reports/paper-runs/README.md, "Does a two-capsule arch hold in this
//! model?"); granular arches are held by friction. This module lets that be tested.
//!
//! The law (Cundall–Strack, one tangential spring per contact). A *contact* is a node pair of
//! two capsules, or a node and a wall or block, closer than the repulsion's range δ₀; its
//! normal n̂ points from the other side to the node and its normal force is the repulsion's
//! |F_n| = ε̄[(1/d)² − (1/δ₀)²]. Each contact keeps ξ, the tangential displacement of the node
//! relative to the other side since the contact formed, and the separation r it had at the
//! last evaluation (r = x_i − x_j for a pair, minimum image; r = x_i at a wall, which is at
//! rest). At every evaluation, with Δr = r − r_last:
//!
//! ξ ← (ξ − (ξ·n̂)n̂) + (Δr − (Δr·n̂)n̂),  F_t = −k_t ξ,  and if |F_t| > μ|F_n|: ξ ← ξ μ|F_n|/|F_t|
//!
//! F_t acts on the node and −F_t on the other node of a pair (Newton's third law: the pair
//! forces sum to zero); a wall takes the reaction. Below the cap the contact sticks: ξ settles
//! where k_t ξ balances the tangential load, so a contact holds a load up to μ|F_n| with no
//! sliding at all. At the cap it slides with |F_t| = μ|F_n|. A contact that opens (d ≥ δ₀) is
//! forgotten. Units: lattice units (k_t force per length, μ dimensionless).
//!
//! The springs are state: they go into the membrane checkpoint (a restored run continues bit
//! for bit) and follow the capsules when some leave through the outlet.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Vector3;

use protocol::scene::FrictionContacts;

use crate::repulsion::{Contact, WALL_CONTACT, Walls};

/// μ and k_t of [`protocol::scene::Friction`], resolved against the repulsion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionLaw {
    /// μ: |F_t| ≤ μ |F_n|.
    pub coefficient: f64,
    /// k_t: tangential stiffness (force per length, lattice units).
    pub stiffness: f64,
    /// Which contacts have friction (the others keep the repulsion only).
    pub contacts: FrictionContacts,
}

/// One contact's spring: ξ and the separation at the last evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spring {
    /// ξ: tangential displacement since the contact formed (lattice units).
    pub xi: Vector3<f64>,
    /// r at the last evaluation: x_i − x_j (pair, minimum image) or x_i (wall).
    pub last: Vector3<f64>,
    /// Evaluation that last saw the contact.
    seen: u64,
}

/// What one friction evaluation did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrictionStats {
    /// Contacts evaluated (pairs and wall contacts).
    pub contacts: usize,
    /// Contacts at the Coulomb cap (sliding).
    pub sliding: usize,
    /// Largest |F_t| (lattice units).
    pub max_force: f64,
}

/// The hash of a spring's key: one multiply-rotate per u64 (the keys are node indices, not
/// input from outside, so no protection against chosen collisions is needed; the default
/// SipHash cost most of the friction pass).
#[derive(Debug, Clone, Copy, Default)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

/// The friction law and every open contact's spring. Keys: `node << 32 | other`, flat node
/// indices of the capsule set (`other` ≥ [`WALL_CONTACT`] for a wall).
#[derive(Debug, Clone)]
pub struct Friction {
    /// μ and k_t.
    pub law: FrictionLaw,
    springs: HashMap<u64, Spring, BuildHasherDefault<KeyHasher>>,
    /// Contacts of the current evaluation, filled by the repulsion (reused).
    pub contacts: Vec<Contact>,
    epoch: u64,
}

fn key(c: &Contact) -> u64 {
    ((c.node as u64) << 32) | c.other as u64
}

fn tangential(v: Vector3<f64>, n: &Vector3<f64>) -> Vector3<f64> {
    v - n * v.dot(n)
}

impl Friction {
    /// No open contact yet; room for `nodes` contacts before any allocation.
    pub fn new(law: FrictionLaw, nodes: usize) -> Friction {
        Friction {
            law,
            springs: HashMap::with_capacity_and_hasher(nodes, Default::default()),
            contacts: Vec::with_capacity(nodes),
            epoch: 0,
        }
    }

    /// Open contacts (springs kept for the next evaluation).
    pub fn open_contacts(&self) -> usize {
        self.springs.len()
    }

    /// Adds the friction forces of [`Friction::contacts`] (recorded by the repulsion at the
    /// same `positions`) to `forces`, updating every spring; forgets contacts that were not
    /// recorded this time.
    pub fn apply(
        &mut self,
        walls: &Walls,
        positions: &[Vector3<f64>],
        forces: &mut [Vector3<f64>],
    ) -> FrictionStats {
        let epoch = self.epoch;
        let FrictionLaw {
            coefficient: mu,
            stiffness: k,
            contacts: kinds,
        } = self.law;
        let mut stats = FrictionStats::default();
        for c in &self.contacts {
            let i = c.node as usize;
            let wall = c.other >= WALL_CONTACT;
            match (kinds, wall) {
                (FrictionContacts::Walls, false) | (FrictionContacts::Capsules, true) => continue,
                _ => stats.contacts += 1,
            }
            let r = if wall {
                positions[i]
            } else {
                walls.minimum_image(positions[i] - positions[c.other as usize])
            };
            let n = Vector3::new(c.normal[0], c.normal[1], c.normal[2]);
            let spring = self.springs.entry(key(c)).or_insert(Spring {
                xi: Vector3::zeros(),
                last: r,
                seen: epoch,
            });
            let slid = walls.minimum_image(r - spring.last);
            let mut xi = tangential(spring.xi, &n) + tangential(slid, &n);
            let cap = mu * c.normal_force;
            let trial = k * xi.norm();
            if trial > cap {
                xi *= cap / trial;
                stats.sliding += 1;
            }
            let f = -k * xi;
            forces[i] += f;
            if !wall {
                forces[c.other as usize] -= f;
            }
            stats.max_force = stats.max_force.max(f.norm());
            spring.xi = xi;
            spring.last = r;
            spring.seen = epoch;
        }
        self.springs.retain(|_, s| s.seen == epoch);
        self.epoch += 1;
        stats
    }

    /// Keeps the springs of the capsules whose `keep` flag is set, renumbering their nodes as
    /// [`crate::capsule_set::CapsuleSet::retain_capsules`] renumbers the positions.
    pub fn retain_capsules(&mut self, keep: &[bool], nodes_per_capsule: usize) {
        let mut new_index = Vec::with_capacity(keep.len());
        let mut next = 0u32;
        for &k in keep {
            new_index.push(k.then_some(next));
            next += k as u32;
        }
        let npc = nodes_per_capsule as u32;
        let map = |node: u32| -> Option<u32> {
            let capsule = (node / npc) as usize;
            new_index
                .get(capsule)
                .copied()
                .flatten()
                .map(|c| c * npc + node % npc)
        };
        let old = std::mem::take(&mut self.springs);
        self.springs.reserve(old.len());
        for (key, spring) in old {
            let (node, other) = ((key >> 32) as u32, key as u32);
            let Some(node) = map(node) else { continue };
            let other = if other >= WALL_CONTACT {
                other
            } else {
                match map(other) {
                    Some(o) => o,
                    None => continue,
                }
            };
            self.springs
                .insert(((node as u64) << 32) | other as u64, spring);
        }
    }

    /// The springs in key order (for a checkpoint): keys, and per key ξ then r_last (6 f64).
    pub fn springs(&self) -> (Vec<u64>, Vec<f64>) {
        let mut keys: Vec<u64> = self.springs.keys().copied().collect();
        keys.sort_unstable();
        let mut values = Vec::with_capacity(6 * keys.len());
        for k in &keys {
            let s = &self.springs[k];
            values.extend([s.xi.x, s.xi.y, s.xi.z, s.last.x, s.last.y, s.last.z]);
        }
        (keys, values)
    }

    /// Replaces the springs by those of a checkpoint ([`Friction::springs`]'s layout). The
    /// lengths must agree (the checkpoint reader checks them).
    pub fn restore_springs(&mut self, keys: &[u64], values: &[f64]) {
        self.springs.clear();
        for (k, v) in keys.iter().zip(values.chunks_exact(6)) {
            self.springs.insert(
                *k,
                Spring {
                    xi: Vector3::new(v[0], v[1], v[2]),
                    last: Vector3::new(v[3], v[4], v[5]),
                    seen: self.epoch,
                },
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walls() -> Walls {
        Walls::new([20, 20, 20], [false, false, true], None)
    }

    fn law() -> FrictionLaw {
        FrictionLaw {
            coefficient: 0.5,
            stiffness: 0.1,
            contacts: FrictionContacts::All,
        }
    }

    /// A node of a pair sliding along +x over its partner, the normal along +y.
    fn pair_contact(normal_force: f64) -> Contact {
        Contact {
            node: 0,
            other: 1,
            normal: [0.0, 1.0, 0.0],
            normal_force,
        }
    }

    #[test]
    fn a_sticking_pair_builds_up_an_opposing_force_equal_and_opposite() {
        let w = walls();
        let mut f = Friction::new(law(), 4);
        let mut x = vec![Vector3::new(5.0, 5.5, 5.0), Vector3::new(5.0, 5.0, 5.0)];
        let mut forces = vec![Vector3::zeros(); 2];
        for step in 0..5 {
            forces.fill(Vector3::zeros());
            f.contacts.clear();
            f.contacts.push(pair_contact(1.0));
            let s = f.apply(&w, &x, &mut forces);
            // Slid 0.01 per step along x so far: ξ = 0.01 · step, F = −k ξ.
            let expected = -0.1 * 0.01 * step as f64;
            assert!(
                (forces[0].x - expected).abs() < 1e-15,
                "step {step}: {forces:?}"
            );
            assert_eq!(forces[0] + forces[1], Vector3::zeros());
            assert_eq!(s.sliding, 0);
            x[0].x += 0.01;
            // A normal approach adds nothing tangential.
            x[0].y -= 0.001;
        }
        assert!(forces[0].y.abs() < 1e-15 && forces[0].z.abs() < 1e-15);
    }

    #[test]
    fn the_force_never_exceeds_mu_times_the_normal_force_and_slides_at_the_cap() {
        let w = walls();
        let mut f = Friction::new(law(), 4);
        let mut x = vec![Vector3::new(5.0, 5.5, 5.0), Vector3::new(5.0, 5.0, 5.0)];
        let normal = 0.02;
        let mut forces = vec![Vector3::zeros(); 2];
        let mut slid = false;
        for _ in 0..50 {
            forces.fill(Vector3::zeros());
            f.contacts.clear();
            f.contacts.push(pair_contact(normal));
            let s = f.apply(&w, &x, &mut forces);
            assert!(forces[0].norm() <= 0.5 * normal * (1.0 + 1e-12));
            slid |= s.sliding == 1;
            x[0].x += 0.05;
        }
        assert!(slid);
        assert!((forces[0].x + 0.5 * normal).abs() < 1e-15, "{forces:?}");
        // Reversing the motion unloads the spring at once: the force drops below the cap.
        x[0].x -= 0.1;
        forces.fill(Vector3::zeros());
        f.contacts.clear();
        f.contacts.push(pair_contact(normal));
        let s = f.apply(&w, &x, &mut forces);
        assert_eq!(s.sliding, 0);
        // Net −0.05 since the last evaluation: ξ = 0.1 − 0.05.
        assert!(
            (forces[0].x - (-0.5 * normal + 0.1 * 0.05)).abs() < 1e-15,
            "{forces:?}"
        );
    }

    #[test]
    fn moving_together_gives_no_force_and_an_open_contact_is_forgotten() {
        let w = walls();
        let mut f = Friction::new(law(), 4);
        let mut x = vec![Vector3::new(5.0, 5.5, 5.0), Vector3::new(5.0, 5.0, 5.0)];
        let mut forces = vec![Vector3::zeros(); 2];
        for _ in 0..5 {
            f.contacts.clear();
            f.contacts.push(pair_contact(1.0));
            f.apply(&w, &x, &mut forces);
            for p in &mut x {
                *p += Vector3::new(0.03, -0.02, 0.07);
            }
        }
        assert_eq!(forces, vec![Vector3::zeros(); 2]);
        assert_eq!(f.open_contacts(), 1);
        f.contacts.clear();
        f.apply(&w, &x, &mut forces);
        assert_eq!(f.open_contacts(), 0);
    }

    #[test]
    fn a_wall_contact_opposes_sliding_across_the_periodic_seam() {
        let w = walls();
        let mut f = Friction::new(law(), 4);
        // A node on the floor (normal +y) sliding along z over the periodic boundary z = 20.
        let mut x = vec![Vector3::new(5.0, 0.0, 19.99)];
        let mut forces = vec![Vector3::zeros()];
        for _ in 0..3 {
            forces.fill(Vector3::zeros());
            f.contacts.clear();
            f.contacts.push(Contact {
                node: 0,
                other: WALL_CONTACT + 2,
                normal: [0.0, 1.0, 0.0],
                normal_force: 1.0,
            });
            f.apply(&w, &x, &mut forces);
            x[0].z += 0.01;
            if x[0].z >= 20.0 {
                x[0].z -= 20.0;
            }
        }
        assert!((forces[0].z + 0.1 * 0.02).abs() < 1e-12, "{forces:?}");
    }

    #[test]
    fn springs_follow_their_capsules_and_round_trip_in_key_order() {
        let mut f = Friction::new(law(), 4);
        let spring = |v: f64| Spring {
            xi: Vector3::new(v, 0.0, 0.0),
            last: Vector3::zeros(),
            seen: 0,
        };
        // Three capsules of 10 nodes: pairs (0,1)→ nodes 3/15, (1,2)→ 12/25, wall at node 27.
        f.springs.insert((3 << 32) | 15, spring(1.0));
        f.springs.insert((12 << 32) | 25, spring(2.0));
        f.springs
            .insert((27 << 32) | (WALL_CONTACT as u64 + 1), spring(3.0));
        f.retain_capsules(&[true, false, true], 10);
        let (keys, values) = f.springs();
        assert_eq!(keys, vec![(17 << 32) | (WALL_CONTACT as u64 + 1)]);
        assert_eq!(values, vec![3.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mut g = Friction::new(law(), 4);
        g.restore_springs(&keys, &values);
        assert_eq!(g.springs(), (keys, values));
    }
}
