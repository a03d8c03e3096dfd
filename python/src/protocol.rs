//! A policy from outside the project, played by the native evaluation: any
//! Python object that follows the policy protocol (`reset`, `act`,
//! `end_episode`, `begin_episode`; python/README.md), reached through
//! `icrl.policy._ProtocolDriver`, which converts to numpy and checks what
//! the object returns. The evaluation itself (tasks, seeds, references,
//! report) is the one `icrl-run eval` runs.

use std::cell::RefCell;
use std::rc::Rc;

use icrl_env::{Action, GoalImage, Observation, Policy};
use pyo3::prelude::*;
use pyo3::types::PyList;

/// The first Python exception a protocol policy raised in an evaluation,
/// kept so that the error the user sees chains it (its traceback included).
pub type Failure = Rc<RefCell<Option<PyErr>>>;

/// One demonstrated episode as the protocol hands it over: goal image, then
/// the H actions, pens and rewards.
type Demo = (Vec<f32>, Vec<[f32; 3]>, Vec<[f32; 2]>, Vec<f32>);

/// A Python protocol driver as an [`icrl_env::Policy`]. Demonstrations
/// read since the last reset are held until the first written episode
/// begins: the protocol's `reset` takes the goal image and all of them.
pub struct ProtocolPolicy {
    driver: Py<PyAny>,
    name: String,
    demos: Vec<Demo>,
    fresh: bool,
    failure: Failure,
}

impl ProtocolPolicy {
    /// Plays `driver` (an `icrl.policy._ProtocolDriver`) under `name`; the
    /// first exception it raises lands in `failure`.
    pub fn new(driver: Py<PyAny>, name: String, failure: Failure) -> ProtocolPolicy {
        ProtocolPolicy { driver, name, demos: Vec::new(), fresh: true, failure }
    }

    /// Calls `method` on the driver; an exception is kept in the failure slot
    /// and becomes the evaluation's error.
    fn call<T>(
        &self,
        method: &str,
        args: impl for<'py> FnOnce(Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyTuple>>,
        out: impl for<'py> FnOnce(&Bound<'py, PyAny>) -> PyResult<T>,
    ) -> icrl_env::Result<T> {
        Python::attach(|py| {
            let result = args(py).and_then(|a| self.driver.bind(py).call_method1(method, a));
            match result.and_then(|r| out(&r)) {
                Ok(v) => Ok(v),
                Err(e) => {
                    let msg = e.value(py).to_string();
                    let mut slot = self.failure.borrow_mut();
                    if slot.is_none() {
                        *slot = Some(e);
                    }
                    Err(icrl_env::Error::Policy(msg))
                }
            }
        })
    }
}

fn tuple<'py>(
    py: Python<'py>,
    items: Vec<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
    pyo3::types::PyTuple::new(py, items)
}

fn floats<'py>(py: Python<'py>, v: &[f32]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyList::new(py, v)?.into_any())
}

impl Policy for ProtocolPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self) -> icrl_env::Result<()> {
        self.demos.clear();
        self.fresh = true;
        Ok(())
    }

    fn observe_episode(
        &mut self,
        goal: &GoalImage,
        steps: &[Observation],
        end: &Observation,
    ) -> icrl_env::Result<()> {
        if !self.fresh {
            return Err(icrl_env::Error::Policy(
                "the policy protocol takes demonstrations at reset only, not after a written episode"
                    .into(),
            ));
        }
        // Step token t + 1 carries a_t, p_t and r_t; the END token the last.
        let after: Vec<&Observation> = steps.iter().skip(1).chain(std::iter::once(end)).collect();
        self.demos.push((
            goal.pixels.clone(),
            after.iter().map(|o| o.prev_action.to_array()).collect(),
            after.iter().map(|o| o.prev_pen).collect(),
            after.iter().map(|o| o.prev_reward).collect(),
        ));
        Ok(())
    }

    fn begin_episode(&mut self, goal: &GoalImage) -> icrl_env::Result<()> {
        if self.fresh {
            self.fresh = false;
            let demos = std::mem::take(&mut self.demos);
            self.call(
                "reset",
                |py| {
                    let demos = demos
                        .iter()
                        .map(|(g, a, p, r)| {
                            let a: Vec<f32> = a.iter().flatten().copied().collect();
                            let p: Vec<f32> = p.iter().flatten().copied().collect();
                            tuple(
                                py,
                                vec![
                                    floats(py, g)?,
                                    floats(py, &a)?,
                                    floats(py, &p)?,
                                    floats(py, r)?,
                                ],
                            )
                            .map(Bound::into_any)
                        })
                        .collect::<PyResult<Vec<_>>>()?;
                    tuple(py, vec![floats(py, &goal.pixels)?, PyList::new(py, demos)?.into_any()])
                },
                |_| Ok(()),
            )
        } else {
            self.call("begin_episode", |py| tuple(py, vec![floats(py, &goal.pixels)?]), |_| Ok(()))
        }
    }

    fn act(&mut self, obs: &Observation) -> icrl_env::Result<Action> {
        let token = obs.to_features();
        self.call(
            "act",
            |py| tuple(py, vec![floats(py, &token)?]),
            |r| Ok(Action::from_array(r.extract::<[f32; 3]>()?)),
        )
    }

    fn end_episode(&mut self, last: &Observation) -> icrl_env::Result<()> {
        let token = last.to_features();
        self.call("end_episode", |py| tuple(py, vec![floats(py, &token)?]), |_| Ok(()))
    }
}
