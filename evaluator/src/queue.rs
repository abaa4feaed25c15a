//! The order in which a person sees waiting questions: round robin over the asking learners,
//! so one busy learner cannot starve the others; within a learner, first come first served.

use std::collections::HashMap;

/// Picks the next question among those waiting.
#[derive(Debug, Default)]
pub struct FairQueue {
    /// When each learner was last served (a counter), absent if never.
    last_served: HashMap<String, u64>,
    served: u64,
}

impl FairQueue {
    /// The index (into `learners`, in arrival order) of the question to answer next: the
    /// earliest question of the learner served least recently.
    pub fn pick(&mut self, learners: &[&str]) -> usize {
        let index = learners
            .iter()
            .enumerate()
            .min_by_key(|(i, learner)| (self.last_served.get(**learner).copied().unwrap_or(0), *i))
            .map_or(0, |(i, _)| i);
        if let Some(learner) = learners.get(index) {
            self.served += 1;
            self.last_served.insert(learner.to_string(), self.served);
        }
        index
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learners_take_turns_and_each_keeps_its_own_order() {
        let mut queue = FairQueue::default();
        let mut waiting = vec!["a", "a", "a", "b", "c"];
        let mut order = Vec::new();
        while !waiting.is_empty() {
            let i = queue.pick(&waiting);
            order.push(waiting.remove(i));
        }
        assert_eq!(order, ["a", "b", "c", "a", "a"]);
        // A learner that was just served waits behind a newcomer.
        assert_eq!(queue.pick(&["a", "d"]), 1);
        assert_eq!(queue.pick(&[]), 0);
    }
}
