//! Training data collected through the wireless link (docs/link.md): every state goes uplink in
//! its own sampling period; a lost packet is not resent, so that sample is missing, and a
//! transition needs both its states. Trajectories are cut at every loss into the runs of
//! delivered samples (runs of one state carry no transition and are dropped).
//!
//! Interpretation: a state packet carries the p state values (quantised as the link says); the
//! applied input u_k is known where the model is trained (the data controller's own record).
//! The test split is not sent: it stays the clean ground truth for evaluation.

use slk_channel::{Direction, Ledger, Link, LinkParams};
use slk_sim::{Dataset, Stream, Trajectory};

use crate::error::Result;

/// One trajectory as received, on its original time axis: lost states are marked and hold
/// the last received one (the first received one before any), so time-indexed rules such as
/// the logic loss's window still line up.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// States x_0..x_T, lost ones filled as described above.
    pub states: Vec<slk_sim::State>,
    /// Inputs u_0..u_{T−1} (known where the model is trained).
    pub inputs: Vec<f64>,
    /// Whether x_k arrived.
    pub delivered: Vec<bool>,
}

impl Received {
    /// A trajectory of which every state arrived.
    pub fn complete(t: &Trajectory) -> Received {
        Received { states: t.states.clone(), inputs: t.inputs.clone(), delivered: vec![true; t.states.len()] }
    }

    /// Whether any state arrived.
    pub fn any(&self) -> bool {
        self.delivered.iter().any(|&d| d)
    }
}

/// The data a remote trainer receives, and what sending it cost.
#[derive(Debug, Clone)]
pub struct LinkedData {
    /// Train and validation splits as received (cut at losses); test as generated.
    pub dataset: Dataset,
    /// The train split as received, on the original time axis.
    pub received_train: Vec<Received>,
    /// The validation split as received, on the original time axis.
    pub received_validation: Vec<Received>,
    /// Packets, values and bits of the uplink.
    pub ledger: Ledger,
    /// Transitions in the training split before and after the link.
    pub transitions: (usize, usize),
}

fn send(trajs: &[Trajectory], link: &mut Link) -> (Vec<Trajectory>, Vec<Received>) {
    let mut out = Vec::new();
    let mut received = Vec::with_capacity(trajs.len());
    for t in trajs {
        let mut rec = Received { states: t.states.clone(), inputs: t.inputs.clone(), delivered: Vec::new() };
        let mut run: Option<(usize, Vec<slk_sim::State>)> = None;
        let flush = |run: &mut Option<(usize, Vec<slk_sim::State>)>, out: &mut Vec<Trajectory>| {
            if let Some((start, states)) = run.take()
                && states.len() >= 2
            {
                let inputs = t.inputs[start..start + states.len() - 1].to_vec();
                out.push(Trajectory { states, inputs });
            }
        };
        for (k, x) in t.states.iter().enumerate() {
            let mut payload = *x;
            let delivered = link.transmit(Direction::Uplink, &mut payload).delivered;
            rec.delivered.push(delivered);
            rec.states[k] = payload;
            if delivered {
                run.get_or_insert_with(|| (k, Vec::new())).1.push(payload);
            } else {
                flush(&mut run, &mut out);
            }
        }
        flush(&mut run, &mut out);
        hold_fill(&mut rec);
        received.push(rec);
    }
    (out, received)
}

/// Replaces every lost state by the last received one (the first received one before any).
fn hold_fill(r: &mut Received) {
    let Some(first) = r.delivered.iter().position(|&d| d) else { return };
    let mut last = r.states[first];
    for (x, &d) in r.states.iter_mut().zip(&r.delivered) {
        if d {
            last = *x;
        } else {
            *x = last;
        }
    }
}

/// Sends the train and validation states of `data` over a link of `params`; the link draws
/// from stream [`Stream::DataLink`] (`which` names the data set) of the data's seed.
pub fn collect_over_link(data: &Dataset, params: &LinkParams, which: u64) -> Result<LinkedData> {
    let stream = Stream::DataLink { system: data.scenario.system.id, which }.id();
    let mut link = Link::with_stream(*params, data.seed, stream)?;
    let before: usize = data.train.iter().map(Trajectory::transitions).sum();
    let (train, received_train) = send(&data.train, &mut link);
    let (validation, received_validation) = send(&data.validation, &mut link);
    let after = train.iter().map(Trajectory::transitions).sum();
    Ok(LinkedData {
        dataset: Dataset { train, validation, ..data.clone() },
        received_train,
        received_validation,
        ledger: *link.ledger(),
        transitions: (before, after),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use slk_sim::{DatasetConfig, Scenario};

    #[test]
    fn losses_cut_trajectories_and_the_ledger_counts_every_state() {
        let data = Dataset::generate(
            &Scenario::paper(1).unwrap(),
            &DatasetConfig { trajectories: 10, ..Default::default() },
            3,
        )
        .unwrap();
        let sent_states: usize = data.train.iter().chain(&data.validation).map(|t| t.states.len()).sum();
        let perfect = collect_over_link(&data, &LinkParams::with_snr_db(150.0), 1).unwrap();
        // Nothing lost, and what arrives is the state as a 32-bit float payload.
        assert_eq!(perfect.dataset.train.len(), data.train.len());
        for (got, sent) in perfect.dataset.train.iter().zip(&data.train) {
            assert_eq!(got.inputs, sent.inputs);
            for (g, s) in got.states.iter().zip(&sent.states) {
                assert_eq!(*g, s.map(|v| f64::from(v as f32)));
            }
        }
        assert_eq!(perfect.ledger.uplink.packets_attempted as usize, sent_states);
        assert_eq!(perfect.ledger.uplink.bits_attempted as usize, sent_states * 4 * 32);
        assert_eq!(perfect.transitions.0, perfect.transitions.1);
        let lossy = collect_over_link(&data, &LinkParams::with_snr_db(5.0), 1).unwrap();
        assert_eq!(lossy.ledger.uplink.packets_attempted as usize, sent_states);
        let lost = sent_states - lossy.ledger.uplink.packets_delivered as usize;
        assert!(lost > sent_states / 5, "about 27 % lost at 5 dB: {lost} of {sent_states}");
        // Each lost state removes up to two transitions, never more.
        let (before, after) = lossy.transitions;
        assert!(after < before && after + 2 * lost >= before, "{before} -> {after} with {lost} lost");
        // Every received run is a contiguous piece of an original trajectory.
        for t in &lossy.dataset.train {
            t.validate(0).unwrap();
            assert!(t.states.len() >= 2);
        }
        assert_eq!(lossy.dataset.test, data.test);
        // On the original time axis: the delivered flags match the ledger, a delivered state
        // is the quantised sent one, a lost one holds the last delivered state.
        let delivered: usize = lossy
            .received_train
            .iter()
            .chain(&lossy.received_validation)
            .map(|r| r.delivered.iter().filter(|&&d| d).count())
            .sum();
        assert_eq!(delivered as u64, lossy.ledger.uplink.packets_delivered);
        for (r, sent) in lossy.received_train.iter().zip(&data.train) {
            assert_eq!(r.states.len(), sent.states.len());
            let first = r.delivered.iter().position(|&d| d).unwrap();
            for k in 0..r.states.len() {
                if r.delivered[k] {
                    assert_eq!(r.states[k], sent.states[k].map(|v| f64::from(v as f32)));
                } else if k > first {
                    assert_eq!(r.states[k], r.states[k - 1]);
                }
            }
        }
    }
}
