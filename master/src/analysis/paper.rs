//! The paper's reported results, as data: the p-values of its Mann–Whitney
//! tests of angular movement (Veenstra et al. 2017, Figure 11 D), each
//! on 12 seeds of 46 000 evaluations under the moving light. The report
//! prints them beside its own.

/// Seeds per condition in the paper's tests.
pub const SEEDS: usize = 12;

/// (panel cap, p): movement at energy cost 0 against cost 8.
const COST_0_VS_8: [(u32, f64); 3] = [(1, 0.0000779), (2, 0.0000300), (5, 0.0050966)];

/// (energy cost, p): movement with at most 1 panel against at most 5.
const SOLAR_1_VS_5: [(f64, f64); 2] = [(0.0, 0.0030495), (8.0, 0.0070689)];

/// A finding of the paper: its p, and whether the first sample of the
/// comparison was the larger.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Finding {
    pub p: f64,
    pub first_larger: bool,
}

/// The paper's finding for movement at cost 0 against cost `high`, at most
/// `max_solar` panels (it tested cost 8 only): more movement at cost 0.
pub fn cost_effect(max_solar: u32, high: f64) -> Option<Finding> {
    (high == 8.0)
        .then(|| COST_0_VS_8.iter().find(|(k, _)| *k == max_solar))
        .flatten()
        .map(|&(_, p)| Finding {
            p,
            first_larger: true,
        })
}

/// The paper's finding for movement with at most `a` panels against at
/// most `b`, at energy cost `cost` (it tested 1 against 5 only): "less
/// modules lead to more movement".
pub fn cap_effect(a: u32, b: u32, cost: f64) -> Option<Finding> {
    ((a, b) == (1, 5))
        .then(|| SOLAR_1_VS_5.iter().find(|(c, _)| *c == cost))
        .flatten()
        .map(|&(_, p)| Finding {
            p,
            first_larger: true,
        })
}
