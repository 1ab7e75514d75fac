//! The in-place L-BFGS's state under argmin's executor: the current flow, its gradient and
//! energy, the iteration count and the termination status.
//!
//! Why not argmin's `IterState`: its `update` clones the parameter into `best_param` on every
//! improving iteration and keeps the previous best as well — an allocation and a copy per
//! iteration, and two more flow fields (16 bytes a pixel) alive for the whole solve. The line
//! search here accepts only points of sufficient decrease, so the energy never rises and the
//! current flow is always the best one: there is nothing to keep.

use crate::flow::Flow;
use argmin::core::{Problem, State, TerminationReason, TerminationStatus};
use std::collections::HashMap;
use std::time::Duration;

/// State of one L-BFGS run over a flow field.
pub struct FlowState {
    param: Option<Flow>,
    gradient: Option<Flow>,
    cost: f64,
    prev_cost: f64,
    best_cost: f64,
    iter: u64,
    last_best_iter: u64,
    max_iters: u64,
    counts: HashMap<String, u64>,
    time: Option<Duration>,
    status: TerminationStatus,
}

impl FlowState {
    /// Sets the flow (builder).
    #[must_use]
    pub fn param(mut self, param: Flow) -> Self {
        self.param = Some(param);
        self
    }

    /// Sets the gradient (builder).
    #[must_use]
    pub fn gradient(mut self, gradient: Flow) -> Self {
        self.gradient = Some(gradient);
        self
    }

    /// Sets the energy, keeping the previous one for the relative-decrease test (builder).
    #[must_use]
    pub fn cost(mut self, cost: f64) -> Self {
        self.prev_cost = std::mem::replace(&mut self.cost, cost);
        self
    }

    /// Sets the iteration budget (builder).
    #[must_use]
    pub fn max_iters(mut self, iters: u64) -> Self {
        self.max_iters = iters;
        self
    }

    /// Moves the flow out.
    pub fn take_param(&mut self) -> Option<Flow> {
        self.param.take()
    }

    /// Moves the gradient out.
    pub fn take_gradient(&mut self) -> Option<Flow> {
        self.gradient.take()
    }

    /// The gradient at the current flow.
    pub fn get_gradient(&self) -> Option<&Flow> {
        self.gradient.as_ref()
    }

    /// The energy before the last step.
    pub fn get_prev_cost(&self) -> f64 {
        self.prev_cost
    }
}

impl State for FlowState {
    type Param = Flow;
    type Float = f64;

    fn new() -> Self {
        FlowState {
            param: None,
            gradient: None,
            cost: f64::INFINITY,
            prev_cost: f64::INFINITY,
            best_cost: f64::INFINITY,
            iter: 0,
            last_best_iter: 0,
            max_iters: u64::MAX,
            counts: HashMap::new(),
            time: None,
            status: TerminationStatus::NotTerminated,
        }
    }

    fn update(&mut self) {
        if self.cost < self.best_cost {
            self.best_cost = self.cost;
            self.last_best_iter = self.iter;
        }
    }

    fn get_param(&self) -> Option<&Flow> {
        self.param.as_ref()
    }

    /// The current flow: the energy never rises (see the module comment).
    fn get_best_param(&self) -> Option<&Flow> {
        self.param.as_ref()
    }

    fn get_max_iters(&self) -> u64 {
        self.max_iters
    }

    fn increment_iter(&mut self) {
        self.iter += 1;
    }

    fn get_iter(&self) -> u64 {
        self.iter
    }

    fn get_cost(&self) -> f64 {
        self.cost
    }

    fn get_best_cost(&self) -> f64 {
        self.best_cost
    }

    fn get_target_cost(&self) -> f64 {
        f64::NEG_INFINITY
    }

    fn func_counts<O>(&mut self, problem: &Problem<O>) {
        for (k, &v) in problem.counts.iter() {
            *self.counts.entry(k.to_string()).or_insert(0) = v;
        }
    }

    fn get_func_counts(&self) -> &HashMap<String, u64> {
        &self.counts
    }

    fn time(&mut self, time: Option<Duration>) -> &mut Self {
        self.time = time;
        self
    }

    fn get_time(&self) -> Option<Duration> {
        self.time
    }

    fn get_last_best_iter(&self) -> u64 {
        self.last_best_iter
    }

    fn is_best(&self) -> bool {
        self.last_best_iter == self.iter
    }

    fn terminate_with(mut self, reason: TerminationReason) -> Self {
        self.status = TerminationStatus::Terminated(reason);
        self
    }

    fn get_termination_status(&self) -> &TerminationStatus {
        &self.status
    }

    fn get_termination_reason(&self) -> Option<&TerminationReason> {
        match &self.status {
            TerminationStatus::Terminated(r) => Some(r),
            TerminationStatus::NotTerminated => None,
        }
    }
}
