//! Parameter averaging of trained networks ("weight averaging" / model soups): the mean of
//! each parameter over several checkpoints of one architecture, typically neighbouring
//! checkpoints of one training run, whose weights lie close together (the annealed learning
//! rate of a continued stage is ≈ 10⁻⁵). For the Bayesian layers both μ and ρ are averaged,
//! so the mean weights an evaluation uses are the mean of the checkpoints' mean weights.
//!
//! Parameters are matched by the order in which burn visits them, which is fixed by the
//! architecture; the caller checks that every checkpoint has the same architecture.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

use super::net::ActorCritic;

/// Every float parameter of a network, flattened, in visiting order.
fn flat_parameters(model: &ActorCritic) -> Vec<Tensor<1>> {
    struct Collect(Vec<Tensor<1>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            let n = t.shape().num_elements();
            self.0.push(t.reshape([n]));
        }
    }
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

/// Replaces each parameter of a network, in visiting order, with the given flat values.
struct Replace {
    values: std::vec::IntoIter<Tensor<1>>,
}

impl ModuleMapper for Replace {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let value = self
            .values
            .next()
            .expect("as many values as parameters: the caller checked the architectures");
        param.map(|t| value.reshape(t.dims()))
    }
}

/// The network whose every parameter is the mean of that parameter over `models`; it keeps the
/// first model's structure and parameter ids. Errors when `models` is empty or the networks do
/// not have the same parameters (count and sizes).
pub fn average_parameters(mut models: Vec<ActorCritic>) -> Result<ActorCritic, String> {
    if models.is_empty() {
        return Err("no networks to average".into());
    }
    let first = models.remove(0);
    let mut sums = flat_parameters(&first);
    for (i, other) in models.iter().enumerate() {
        let params = flat_parameters(other);
        let same_sizes = params.len() == sums.len()
            && params
                .iter()
                .zip(&sums)
                .all(|(a, b)| a.shape().num_elements() == b.shape().num_elements());
        if !same_sizes {
            return Err(format!(
                "network {} has other parameters than network 1 ({} tensors against {})",
                i + 2,
                params.len(),
                sums.len()
            ));
        }
        for (sum, p) in sums.iter_mut().zip(params) {
            *sum = sum.clone() + p;
        }
    }
    let count = (models.len() + 1) as f64;
    let means: Vec<Tensor<1>> = sums.into_iter().map(|s| s / count).collect();
    Ok(first.map(&mut Replace {
        values: means.into_iter(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{NetConfig, PolicyKind};

    fn values(model: &ActorCritic) -> Vec<f32> {
        flat_parameters(model)
            .into_iter()
            .flat_map(|t| t.into_data().try_to_vec::<f32>().unwrap())
            .collect()
    }

    fn network(kind: PolicyKind, seed: u64, human_count: usize) -> ActorCritic {
        let device = Device::flex();
        let w = NetConfig::default().widths();
        crate::nn::seeded_init(
            ActorCritic::new(kind, &w, 0.0, -5.0, human_count, &device),
            seed,
        )
    }

    #[test]
    fn averaged_parameters_are_the_elementwise_mean() {
        let kind = PolicyKind::BnbrlPlus;
        let (a, b, c) = (
            network(kind, 1, 3),
            network(kind, 2, 3),
            network(kind, 3, 3),
        );
        let (va, vb, vc) = (values(&a), values(&b), values(&c));
        assert_ne!(va, vb, "the test needs different networks");
        let mean = values(&average_parameters(vec![a, b, c]).unwrap());
        assert_eq!(mean.len(), va.len());
        for i in 0..mean.len() {
            let expected = (va[i] + vb[i] + vc[i]) / 3.0;
            assert!(
                (mean[i] - expected).abs() <= 1e-6 * (1.0 + expected.abs()),
                "parameter {i}: {} against {expected}",
                mean[i]
            );
        }
    }

    #[test]
    fn one_network_averages_to_itself() {
        let a = network(PolicyKind::GstHhAttn, 4, 3);
        let before = values(&a);
        assert_eq!(values(&average_parameters(vec![a]).unwrap()), before);
    }

    #[test]
    fn networks_of_other_architectures_are_refused() {
        let err = average_parameters(vec![
            network(PolicyKind::BnbrlPlus, 1, 3),
            network(PolicyKind::GstHhAttn, 1, 3),
        ])
        .expect_err("different kinds must not average");
        assert!(err.contains("network 2"), "{err}");
        assert!(average_parameters(Vec::new()).is_err());
    }
}
