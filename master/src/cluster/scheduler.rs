//! The scheduler: which worker runs which task, and what happens when a
//! worker dies, stalls or lies. A plain state object behind a std mutex
//! that is never held across an `.await`, in domain types only: tasks are
//! genomes under a run's [`RunContext`], workers are sent [`ToWorker`]
//! messages and send [`FromWorker`] ones (results decoded), and a refused
//! message is a [`Refusal`]. The gRPC handler in [`super::service`]
//! converts to and from the wire and calls it.
//!
//! **Invariant** (checked after every event in the unit tests): every task
//! is either queued, leased to at least one connected worker, or answered.
//! - A worker asks for work with credits and is sent queued tasks.
//! - A worker whose stream ends or whose heartbeats stop (a sweep every
//!   second) is dropped; the task it was running is charged to it, and all
//!   its tasks go back to the front of the queue.
//! - A result is checked against its task ([`crate::cluster::result_check`]). A
//!   refused result is charged to its task like a crash, its sender is
//!   dropped, and its tasks are requeued at once.
//! - A result for a task the worker was never given (or a second one) is a
//!   protocol violation: the worker is dropped the same way.
//! - A task charged by [`ALLOWED_FAILURES`] distinct workers (by name) is
//!   answered as failed, with the reason, and the run goes on. So is a task
//!   charged that often when every connected worker of its kind has failed
//!   it already (one worker restarted three times, say). A single rogue
//!   connection that keeps taking a task and dropping it cannot fail it.
//! - When the queue is empty, an idle worker is given a copy of the
//!   longest-running leased task once it has run for [`STRAGGLER_AFTER`]
//!   (at most [`MAX_LEASES`] leases per task), so one slow worker cannot
//!   stall a round. The first valid answer wins; a late copy keeps its
//!   worker's slot until its own answer comes.

use crate::cluster::result_check::{self, Expected, Reply};
use pulvinus_common::scenario::{Evaluation, Scenario, Status, Trace};
use pulvinus_common::{BodyPlan, Genome};
use pulvinus_worker::PhysicsSettings;
use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
use tokio::time::Instant;

/// A worker that has been silent this long is taken for dead.
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(10);
/// Workers send heartbeats this often.
pub const HEARTBEAT_INTERVAL: Duration = Duration::from_millis(1000);
/// Distinct workers a task may take down (or be refused from) before it is
/// recorded as failed.
pub const ALLOWED_FAILURES: u32 = 3;
/// Most simultaneous leases of one task (the original and one re-issue).
pub const MAX_LEASES: usize = 2;
/// A task leased this long ago may be re-issued to an idle worker. Tasks
/// take milliseconds; re-issuing every round's last task at once would only
/// duplicate work on a healthy cluster.
pub const STRAGGLER_AFTER: Duration = Duration::from_secs(2);

/// Runs that share a scheduler (a grid's cells at once) number their
/// tasks apart: run `k`'s ids from `k << RUN_TASK_SHIFT`, so a task's run
/// is `id >> RUN_TASK_SHIFT` (a single run's is 0), and an answer wakes
/// only the run that waits for it.
pub const RUN_TASK_SHIFT: u32 = 40;

fn run_of(task_id: u64) -> u64 {
    task_id >> RUN_TASK_SHIFT
}

/// An answered task.
#[derive(Clone, Debug)]
pub struct Answer {
    pub task_id: u64,
    pub evaluation: Evaluation,
    /// The measured trace a hardware worker returns.
    pub trace: Option<Trace>,
    pub worker: String,
    pub seconds: f64,
}

/// The kinds of worker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkerKind {
    /// Simulates.
    Simulation,
    /// Drives the real servo bus; takes hardware tasks only.
    Hardware,
}

impl WorkerKind {
    pub fn name(&self) -> &'static str {
        match self {
            WorkerKind::Simulation => "simulation",
            WorkerKind::Hardware => "hardware",
        }
    }
}

/// What every task of a run is evaluated under, sent to a worker once.
#[derive(Clone, Debug, PartialEq)]
pub struct RunContext {
    pub id: u64,
    pub scenario: Scenario,
    pub physics: PhysicsSettings,
}

/// What the scheduler sends a worker (the service puts it on the wire).
#[derive(Clone, Debug)]
pub enum ToWorker {
    /// A run's context, before the first task under it.
    Context(Arc<RunContext>),
    /// A task: a genome to evaluate under the context named.
    Task {
        task_id: u64,
        context_id: u64,
        genome: Arc<Genome>,
    },
    /// The master is going: leave, for good if the run is over, or to
    /// reconnect for a while if only this master is stopping.
    Shutdown { reason: String, run_over: bool },
}

/// What a worker sends the scheduler (the service takes it off the wire).
#[derive(Clone, Debug)]
pub enum FromWorker {
    /// A hello after the first (the service handles the first).
    Hello,
    Heartbeat,
    /// This many more tasks may be sent.
    Request {
        free_slots: u32,
    },
    Result(Reply),
}

/// Why a worker's message ended its connection (it has been dropped).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// It was dropped before (a message that crossed its departure).
    #[error("{0}")]
    Gone(String),
    /// It broke the protocol or sent a result that does not hold.
    #[error("{0}")]
    Invalid(String),
}

/// What the outbound half of a worker's stream carries.
pub type Outbound = mpsc::Sender<ToWorker>;

struct TaskEntry {
    genome: Arc<Genome>,
    context_id: u64,
    /// What a valid answer may be.
    expected: Expected,
    /// The kind of worker that may run it.
    kind: WorkerKind,
    /// Workers currently holding it, and since when.
    leases: Vec<(u64, Instant)>,
    /// Times it took a worker down or was refused.
    failures: u32,
    /// The distinct workers (by name) it was charged to.
    failed_by: Vec<String>,
}

struct WorkerEntry {
    /// For logs and the run store.
    name: String,
    /// Who it is for counting failures: its name, or its address if unnamed.
    identity: String,
    kind: WorkerKind,
    sender: Outbound,
    /// Tasks it runs at once; credits beyond them are for tasks held ready.
    slots: usize,
    free: u32,
    /// Tasks it was sent and has not answered, each with its place in the
    /// order of sending. A copy another worker answered first stays here
    /// until its own late result comes back: it still occupies a slot.
    leased: HashMap<u64, u64>,
    /// The run contexts it was sent (each goes once, before its first task).
    contexts: HashSet<u64>,
    last_seen: Instant,
    /// Results it sent that were accepted.
    done: u64,
}

/// A worker as the dashboard lists it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct WorkerStatus {
    pub name: String,
    pub kind: &'static str,
    pub slots: usize,
    /// Tasks it holds now (running or held ready).
    pub holding: usize,
    /// Results it sent that were accepted.
    pub done: u64,
    /// Tasks charged to it (by its name, over reconnections): they took it
    /// down or it sent an invalid result for them.
    pub failures: u32,
    /// Since it was last heard from (a message or a heartbeat), s.
    pub seconds_since_heard: f64,
    /// Why it left, for a worker no longer connected.
    pub left: Option<String>,
}

/// A worker that left, kept for the dashboard.
struct Departed {
    status: WorkerStatus,
    last_seen: Instant,
}

/// Departed workers the scheduler remembers, the newest.
const DEPARTED_KEPT: usize = 64;

/// The scheduler's state.
#[derive(Default)]
struct State {
    queue: VecDeque<u64>,
    tasks: HashMap<u64, TaskEntry>,
    workers: HashMap<u64, WorkerEntry>,
    next_worker: u64,
    /// Tasks sent so far, to number each lease.
    sent: u64,
    answers: Vec<Answer>,
    /// Who waits in [`Scheduler::collect`], by the run of its tasks.
    waiting: Vec<(u64, Arc<Notify>)>,
    /// Every run context tasks were submitted under, its id its place + 1.
    contexts: Vec<Arc<RunContext>>,
    /// Tasks charged to each worker identity.
    charged: HashMap<String, u32>,
    /// Worker identities that have had a result accepted: only a task
    /// that also took one of them down is recorded as failed, for a
    /// client that never answers anything proves nothing about a task.
    proven: HashSet<String>,
    /// Workers that left, oldest first.
    departed: VecDeque<Departed>,
    /// Before this time no task can be a straggler: set by a look that
    /// found none, from the oldest lease then running (a lease given out
    /// later is newer still). Saves looking over every task each time an
    /// idle slot finds the queue empty, which a grid's cells, submitting
    /// task by task to a shared pool, made once per task.
    no_straggler_before: Option<Instant>,
}

impl State {
    /// The id of the run context of `scenario` and `physics`, made if new.
    fn context_id(&mut self, scenario: &Scenario, physics: &PhysicsSettings) -> u64 {
        if let Some(c) = self
            .contexts
            .iter()
            .find(|c| c.scenario == *scenario && c.physics == *physics)
        {
            return c.id;
        }
        let id = self.contexts.len() as u64 + 1;
        self.contexts.push(Arc::new(RunContext {
            id,
            scenario: *scenario,
            physics: *physics,
        }));
        id
    }
}

/// A [`Scheduler::collect`] call's place among those waiting, by the runs
/// of its tasks; left when the call returns or is dropped.
struct Waiting<'s> {
    scheduler: &'s Scheduler,
    /// Notified when an answer for one of its runs comes.
    woken: Arc<Notify>,
}

impl<'s> Waiting<'s> {
    fn new(scheduler: &'s Scheduler, ids: &[u64]) -> Self {
        let woken = Arc::new(Notify::new());
        let mut runs: Vec<u64> = ids.iter().map(|&t| run_of(t)).collect();
        runs.sort_unstable();
        runs.dedup();
        let mut state = scheduler.lock();
        for run in runs {
            state.waiting.push((run, woken.clone()));
        }
        Waiting { scheduler, woken }
    }
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.scheduler
            .lock()
            .waiting
            .retain(|(_, w)| !Arc::ptr_eq(w, &self.woken));
    }
}

/// Which of a dropped worker's tasks are charged for its loss.
#[derive(Clone, Copy)]
enum Blame {
    /// The tasks it was running (its oldest `slots`): it died or went silent.
    Running,
    /// This task alone: its result was refused.
    Task(u64),
    /// None: it broke the protocol, which no task made it do.
    Nothing,
}

/// Leases tasks to workers and collects their answers.
#[derive(Clone)]
pub struct Scheduler {
    state: Arc<Mutex<State>>,
    /// Set once the run is over: workers leaving then is expected.
    closing: Arc<std::sync::atomic::AtomicBool>,
}

impl Default for Scheduler {
    fn default() -> Self {
        Self::new()
    }
}

impl Scheduler {
    pub fn new() -> Self {
        Scheduler {
            state: Arc::new(Mutex::new(State::default())),
            closing: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Number of connected simulation workers.
    pub fn workers(&self) -> usize {
        self.workers_of(WorkerKind::Simulation)
    }

    /// Slots of the connected simulation workers: the tasks they run at once.
    pub fn simulation_slots(&self) -> usize {
        self.lock()
            .workers
            .values()
            .filter(|w| w.kind == WorkerKind::Simulation)
            .map(|w| w.slots)
            .sum()
    }

    /// Slots of the connected simulation workers that have nothing to run
    /// and nothing queued to be sent to them: what a grid's automatic
    /// concurrency samples to see whether its cells keep the pool busy. A
    /// slot counts as busy while its worker holds a task for it (running,
    /// or on its way); 0 while simulation tasks wait in the queue.
    pub fn idle_simulation_slots(&self) -> usize {
        let state = self.lock();
        let waiting = state.queue.iter().any(|t| {
            state
                .tasks
                .get(t)
                .is_some_and(|e| e.kind == WorkerKind::Simulation)
        });
        if waiting {
            return 0;
        }
        state
            .workers
            .values()
            .filter(|w| w.kind == WorkerKind::Simulation)
            .map(|w| w.slots.saturating_sub(w.leased.len()))
            .sum()
    }

    /// Number of connected workers of one kind.
    pub fn workers_of(&self, kind: WorkerKind) -> usize {
        self.lock()
            .workers
            .values()
            .filter(|w| w.kind == kind)
            .count()
    }

    /// Queues tasks for simulation workers: each a task id, a genome and
    /// the robot it develops into, all evaluated under `scenario` and
    /// `physics` (a run's context, sent to each worker once).
    pub fn submit<'g>(
        &self,
        scenario: &Scenario,
        physics: &PhysicsSettings,
        tasks: impl IntoIterator<Item = (u64, &'g Genome, &'g BodyPlan)>,
    ) {
        self.submit_for(WorkerKind::Simulation, scenario, physics, tasks);
    }

    /// Queues tasks for workers of one kind: a hardware task goes only to
    /// a hardware worker, and is never run twice at once.
    pub fn submit_for<'g>(
        &self,
        kind: WorkerKind,
        scenario: &Scenario,
        physics: &PhysicsSettings,
        tasks: impl IntoIterator<Item = (u64, &'g Genome, &'g BodyPlan)>,
    ) {
        let entries: Vec<(u64, TaskEntry)> = tasks
            .into_iter()
            .map(|(task_id, genome, plan)| {
                let entry = TaskEntry {
                    expected: Expected::of(plan, scenario),
                    genome: Arc::new(genome.clone()),
                    context_id: 0,
                    kind,
                    leases: vec![],
                    failures: 0,
                    failed_by: vec![],
                };
                (task_id, entry)
            })
            .collect();
        let mut state = self.lock();
        let context = state.context_id(scenario, physics);
        for (task_id, mut entry) in entries {
            entry.context_id = context;
            state.queue.push_back(task_id);
            state.tasks.insert(task_id, entry);
        }
        Self::dispatch(&mut state);
    }

    /// Waits until every task in `ids` is answered, and returns the answers.
    pub async fn collect(&self, ids: &[u64]) -> HashMap<u64, Answer> {
        let wanted: HashSet<u64> = ids.iter().copied().collect();
        let mut got: HashMap<u64, Answer> = HashMap::new();
        let waiting = Waiting::new(self, ids);
        loop {
            {
                // Only this caller's: runs sharing the scheduler at once
                // (a grid's concurrent cells) each collect their own.
                let mut state = self.lock();
                if !state.answers.is_empty() {
                    let mut others = Vec::new();
                    for a in std::mem::take(&mut state.answers) {
                        if wanted.contains(&a.task_id) {
                            got.entry(a.task_id).or_insert(a);
                        } else {
                            others.push(a);
                        }
                    }
                    state.answers = others;
                }
            }
            if got.len() == wanted.len() {
                return got;
            }
            // An answer for one of these runs wakes this caller (a permit
            // is kept if it comes before the wait); the timeout is a
            // backstop.
            let _ =
                tokio::time::timeout(Duration::from_millis(500), waiting.woken.notified()).await;
        }
    }

    /// Wakes whoever collects the run of `task_id`.
    fn wake_run_of(state: &State, task_id: u64) {
        let run = run_of(task_id);
        for (r, woken) in &state.waiting {
            if *r == run {
                woken.notify_one();
            }
        }
    }

    fn status_of(worker: &WorkerEntry, charged: &HashMap<String, u32>) -> WorkerStatus {
        WorkerStatus {
            name: worker.name.clone(),
            kind: worker.kind.name(),
            slots: worker.slots,
            holding: worker.leased.len(),
            done: worker.done,
            failures: charged.get(&worker.identity).copied().unwrap_or(0),
            seconds_since_heard: worker.last_seen.elapsed().as_secs_f64(),
            left: None,
        }
    }

    /// The connected workers in the order they joined, then those that
    /// left (the newest first, at most [`DEPARTED_KEPT`]).
    pub fn roster(&self) -> Vec<WorkerStatus> {
        let state = self.lock();
        let mut ids: Vec<&u64> = state.workers.keys().collect();
        ids.sort_unstable();
        let mut out: Vec<WorkerStatus> = ids
            .into_iter()
            .map(|w| Self::status_of(&state.workers[w], &state.charged))
            .collect();
        out.extend(state.departed.iter().rev().map(|d| WorkerStatus {
            seconds_since_heard: d.last_seen.elapsed().as_secs_f64(),
            ..d.status.clone()
        }));
        out
    }

    /// Registers a worker that said hello; returns its number.
    pub fn join(
        &self,
        name: String,
        identity: String,
        kind: WorkerKind,
        slots: u32,
        sender: Outbound,
    ) -> u64 {
        let mut state = self.lock();
        state.next_worker += 1;
        let w = state.next_worker;
        tracing::info!(worker = name, slots, kind = kind.name(), "worker joined");
        state.workers.insert(
            w,
            WorkerEntry {
                name,
                identity,
                kind,
                sender,
                slots: slots.max(1) as usize,
                free: 0,
                leased: HashMap::new(),
                contexts: HashSet::new(),
                last_seen: Instant::now(),
                done: 0,
            },
        );
        w
    }

    fn answer(
        state: &mut State,
        task_id: u64,
        evaluation: Evaluation,
        trace: Option<Trace>,
        worker: String,
        seconds: f64,
    ) -> bool {
        if state.tasks.remove(&task_id).is_none() {
            return false;
        }
        state.queue.retain(|&t| t != task_id);
        state.answers.push(Answer {
            task_id,
            evaluation,
            trace,
            worker,
            seconds,
        });
        Self::wake_run_of(state, task_id);
        true
    }

    /// Hands queued tasks (or, with nothing queued, copies of the oldest
    /// running ones) to workers with free slots. Long because the choice
    /// of a worker's next task (queued, held ready, or a straggler's copy)
    /// and its sending (its run context first) are one decision under the
    /// lock, kept together so the invariant is read in one place.
    fn dispatch(state: &mut State) {
        let mut ids: Vec<u64> = state.workers.keys().copied().collect();
        ids.sort_unstable();
        // One clock reading and one look for stragglers per dispatch, not
        // one per running task per idle worker: with a pool larger than
        // the tasks in flight, that scan was a quarter of the master's CPU.
        let now = Instant::now();
        let straggler = |e: &TaskEntry| {
            e.kind == WorkerKind::Simulation
                && e.leases.len() < MAX_LEASES
                && e.leases.first().is_some_and(|(_, since)| {
                    now.saturating_duration_since(*since) >= STRAGGLER_AFTER
                })
        };
        // Whether any task is a straggler, and per kind the queued tasks and
        // the slots: each worked out when first needed in this dispatch and
        // kept up to date as tasks go out, not once per task handed out
        // (with a grid's cells sharing a pool, hundreds of tasks are queued
        // or running, and those scans under the lock held the pool back).
        let mut any_straggler: Option<bool> = None;
        let mut per_kind: [Option<(usize, usize)>; 2] = [None, None];
        for w in ids {
            while let Some(worker) = state.workers.get(&w) {
                if worker.free == 0 {
                    break;
                }
                let kind = worker.kind;
                let of_kind = |t: &u64| state.tasks.get(t).is_some_and(|e| e.kind == kind);
                let queued = state.queue.iter().position(of_kind);
                // A task held ready behind a busy slot waits for that slot;
                // near the end of a round an idle worker could have run it.
                // So ready-tasks are handed out only while the queue still
                // holds a task for every slot of this kind.
                let ready_task = worker.leased.len() >= worker.slots;
                if ready_task {
                    let (queued_of_kind, slots) =
                        *per_kind[kind as usize].get_or_insert_with(|| {
                            let slots = state
                                .workers
                                .values()
                                .filter(|x| x.kind == kind)
                                .map(|x| x.slots)
                                .sum();
                            (state.queue.iter().filter(|t| of_kind(t)).count(), slots)
                        });
                    if queued_of_kind <= slots {
                        break;
                    }
                }
                let next = match queued.and_then(|i| state.queue.remove(i)) {
                    Some(t) => {
                        if let Some((queued_of_kind, _)) = &mut per_kind[kind as usize] {
                            *queued_of_kind -= 1;
                        }
                        Some(t)
                    }
                    None if ready_task => None,
                    None if !*any_straggler.get_or_insert_with(|| {
                        if state.no_straggler_before.is_some_and(|t| now < t) {
                            return false;
                        }
                        let any = state.tasks.values().any(straggler);
                        state.no_straggler_before = (!any).then(|| {
                            let oldest = state
                                .tasks
                                .values()
                                .filter(|e| e.kind == WorkerKind::Simulation)
                                .filter_map(|e| e.leases.first().map(|(_, since)| *since))
                                .fold(now, Instant::min);
                            oldest + STRAGGLER_AFTER
                        });
                        any
                    }) =>
                    {
                        None
                    }
                    None => state
                        .tasks
                        .iter()
                        .filter(|(id, e)| {
                            kind == WorkerKind::Simulation
                                && straggler(e)
                                && !worker.leased.contains_key(id)
                        })
                        .min_by_key(|(id, e)| (e.leases[0].1, **id))
                        .map(|(id, _)| *id),
                };
                let Some(task_id) = next else { break };
                let Some(entry) = state.tasks.get_mut(&task_id) else {
                    continue;
                };
                if let Some((_, since)) = entry.leases.first() {
                    tracing::info!(
                        task_id,
                        "re-issued to a second worker: running for {:?}",
                        since.elapsed()
                    );
                }
                let context_id = entry.context_id;
                let task = ToWorker::Task {
                    task_id,
                    context_id,
                    genome: entry.genome.clone(),
                };
                let worker = state.workers.get_mut(&w).expect("present");
                let context_sent = worker.contexts.contains(&context_id) || {
                    let context = state.contexts[context_id as usize - 1].clone();
                    let sent = worker.sender.try_send(ToWorker::Context(context)).is_ok();
                    if sent {
                        worker.contexts.insert(context_id);
                    }
                    sent
                };
                if !context_sent || worker.sender.try_send(task).is_err() {
                    // The stream is gone or full; the sweep will clean it up.
                    // (A straggler copy is still running elsewhere.)
                    if entry.leases.is_empty() {
                        state.queue.push_front(task_id);
                        if let Some((queued_of_kind, _)) = &mut per_kind[kind as usize] {
                            *queued_of_kind += 1;
                        }
                    }
                    break;
                }
                entry.leases.push((w, Instant::now()));
                worker.free -= 1;
                state.sent += 1;
                worker.leased.insert(task_id, state.sent);
                if entry.leases.len() > 1 {
                    // A copy went out: there may be no straggler left.
                    any_straggler = None;
                }
            }
        }
    }

    /// Charges `task_id` to a worker; true once it has failed for good.
    fn charge(state: &mut State, task_id: u64, identity: &str) -> bool {
        let Some(entry) = state.tasks.get_mut(&task_id) else {
            return false;
        };
        entry.failures += 1;
        *state.charged.entry(identity.to_owned()).or_default() += 1;
        if !entry.failed_by.iter().any(|i| i == identity) {
            entry.failed_by.push(identity.to_owned());
        }
        let kind = entry.kind;
        // The worker being charged has left the roster already, and it
        // failed the task: "every worker failed it" is over the rest.
        let every_other_worker_failed_it = state
            .workers
            .values()
            .filter(|w| w.kind == kind)
            .all(|w| entry.failed_by.contains(&w.identity));
        let failed_a_proven_worker = entry.failed_by.iter().any(|i| state.proven.contains(i));
        failed_a_proven_worker
            && (entry.failed_by.len() >= ALLOWED_FAILURES as usize
                || (entry.failures >= ALLOWED_FAILURES && every_other_worker_failed_it))
    }

    /// Removes a worker under the lock: its tasks go back to the front of
    /// the queue, those blamed are charged, and those charged enough are
    /// answered as failed.
    fn remove_worker(&self, state: &mut State, w: u64, why: &str, blame: Blame) {
        let Some(worker) = state.workers.remove(&w) else {
            return;
        };

        // It ran its tasks in the order it was sent them, `slots` at a time:
        // the oldest were running, the rest only held ready, and only a task
        // that was running can have taken the worker down.
        let mut held: Vec<(u64, u64)> = worker.leased.iter().map(|(&t, &n)| (n, t)).collect();
        held.sort_unstable();
        let mut failed = vec![];
        let mut requeue = vec![];
        for (i, (_, task_id)) in held.into_iter().enumerate() {
            let Some(entry) = state.tasks.get_mut(&task_id) else {
                continue; // a late copy of a task answered elsewhere
            };
            entry.leases.retain(|(holder, _)| *holder != w);
            let blamed = match blame {
                Blame::Running => i < worker.slots,
                Blame::Task(t) => t == task_id,
                Blame::Nothing => false,
            };
            if blamed && Self::charge(state, task_id, &worker.identity) {
                failed.push(task_id);
            } else if state.tasks[&task_id].leases.is_empty() {
                requeue.push(task_id);
            }
        }
        // Listed as it left, its charges for this loss counted.
        if state.departed.len() == DEPARTED_KEPT {
            state.departed.pop_front();
        }
        state.departed.push_back(Departed {
            status: WorkerStatus {
                left: Some(why.to_owned()),
                holding: 0,
                ..Self::status_of(&worker, &state.charged)
            },
            last_seen: worker.last_seen,
        });
        if self.closing.load(std::sync::atomic::Ordering::SeqCst) {
            tracing::debug!(worker = worker.name, "worker left: {why}");
        } else {
            tracing::warn!(
                worker = worker.name,
                "worker lost: {why}; {} tasks requeued",
                requeue.len()
            );
        }
        for task_id in requeue.into_iter().rev() {
            state.queue.push_front(task_id);
        }
        for task_id in failed {
            let entry = &state.tasks[&task_id];
            let reason = format!(
                "task took down {} workers ({}; last: {why})",
                entry.failures,
                entry.failed_by.join(", ")
            );
            tracing::error!(task_id, "{reason}; recorded as failed");
            Self::answer(
                state,
                task_id,
                Evaluation::failed(Status::Failed(reason)),
                None,
                "none".into(),
                0.0,
            );
        }
        Self::dispatch(state);
    }

    /// Drops a worker whose stream ended or broke; the task it was running
    /// is charged for it.
    pub fn lose_worker(&self, w: u64, why: &str) {
        let mut state = self.lock();
        self.remove_worker(&mut state, w, why, Blame::Running);
    }

    /// Drops workers that have missed their heartbeats.
    pub fn sweep(&self) {
        let silent: Vec<u64> = {
            let state = self.lock();
            state
                .workers
                .iter()
                .filter(|(_, w)| w.last_seen.elapsed() > HEARTBEAT_TIMEOUT)
                .map(|(id, _)| *id)
                .collect()
        };
        for w in silent {
            self.lose_worker(w, "missed its heartbeats");
        }
        // Stragglers become eligible for re-issue with time alone.
        Self::dispatch(&mut self.lock());
    }

    /// Tells every worker to leave.
    pub fn shutdown(&self, reason: &str, run_over: bool) {
        self.closing
            .store(true, std::sync::atomic::Ordering::SeqCst);
        let state = self.lock();
        for w in state.workers.values() {
            let _ = w.sender.try_send(ToWorker::Shutdown {
                reason: reason.into(),
                run_over,
            });
        }
    }

    /// Handles one message from worker `w`. An `Err` is why its stream
    /// ends; the worker has then been dropped already.
    pub fn on_message(&self, w: u64, message: FromWorker) -> Result<(), Refusal> {
        let mut state = self.lock();
        let Some(worker) = state.workers.get_mut(&w) else {
            return Err(Refusal::Gone("this worker was dropped".into()));
        };
        worker.last_seen = Instant::now();
        match message {
            FromWorker::Hello => {
                let why = "sent a second hello";
                self.remove_worker(&mut state, w, why, Blame::Nothing);
                Err(Refusal::Invalid(why.into()))
            }
            FromWorker::Heartbeat => Ok(()),
            FromWorker::Request { free_slots } => {
                worker.free = (worker.free + free_slots).min(1024);
                Self::dispatch(&mut state);
                Ok(())
            }
            FromWorker::Result(r) => {
                let task_id = r.task_id;
                if !worker.leased.contains_key(&task_id) {
                    // Honest workers answer each task they were sent once.
                    let why = format!("sent a result for task {task_id}, which it does not hold");
                    tracing::warn!(worker = worker.name, "{why}");
                    self.remove_worker(&mut state, w, &why, Blame::Nothing);
                    return Err(Refusal::Invalid(why));
                }
                if !state.tasks.contains_key(&task_id) {
                    state
                        .workers
                        .get_mut(&w)
                        .expect("present")
                        .leased
                        .remove(&task_id);
                    tracing::debug!(task_id, "late copy answered; its slot is free again");
                    return Ok(());
                }
                let entry = &state.tasks[&task_id];
                let checked = r.answer.and_then(|(evaluation, trace)| {
                    result_check::check(&entry.expected, &evaluation, trace.as_ref())?;
                    Ok((evaluation, trace))
                });
                let (evaluation, trace) = match checked {
                    Ok(checked) => checked,
                    Err(why) => {
                        let why = format!("sent an invalid result for task {task_id}: {why}");
                        let name = &state.workers[&w].name;
                        tracing::warn!(worker = name, "result refused: {why}");
                        self.remove_worker(&mut state, w, &why, Blame::Task(task_id));
                        return Err(Refusal::Invalid(why));
                    }
                };
                let seconds = r.seconds;
                let worker = state.workers.get_mut(&w).expect("present");
                worker.leased.remove(&task_id);
                worker.done += 1;
                let name = worker.name.clone();
                let identity = worker.identity.clone();
                state.proven.insert(identity);
                Self::answer(&mut state, task_id, evaluation, trace, name, seconds);
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::proto::v1 as wire;
    use pulvinus_common::scenario::Scenario;
    use pulvinus_common::{SeededRng, Variation, genome::DEFAULT_LAYOUT};
    use rand::{RngExt, SeedableRng};

    /// The invariant: every task queued (once, unleased) or leased to a
    /// connected worker that knows it holds it.
    fn check_invariant(state: &State) {
        let queued: HashSet<u64> = state.queue.iter().copied().collect();
        assert_eq!(queued.len(), state.queue.len(), "a task queued twice");
        for (id, entry) in &state.tasks {
            let is_queued = queued.contains(id);
            let is_leased = !entry.leases.is_empty();
            assert!(
                is_queued != is_leased,
                "task {id}: queued {is_queued}, leased {is_leased}"
            );
            let holders: HashSet<u64> = entry.leases.iter().map(|(w, _)| *w).collect();
            assert_eq!(holders.len(), entry.leases.len(), "task {id} leased twice");
            for w in holders {
                let worker = state
                    .workers
                    .get(&w)
                    .unwrap_or_else(|| panic!("task {id} leased to departed worker {w}"));
                assert!(
                    worker.leased.contains_key(id),
                    "worker {w} forgot task {id}"
                );
            }
        }
        for id in &state.queue {
            assert!(
                state.tasks.contains_key(id),
                "answered task {id} still queued"
            );
        }
        for (w, worker) in &state.workers {
            for id in worker.leased.keys() {
                if let Some(entry) = state.tasks.get(id) {
                    assert!(
                        entry.leases.iter().any(|(h, _)| h == w),
                        "worker {w} holds task {id} without a lease"
                    );
                }
            }
        }
    }

    /// Random genomes with the robots they develop into (default scenario).
    fn tasks(ids: std::ops::Range<u64>) -> Vec<(u64, Genome, BodyPlan)> {
        let mut rng = SeededRng::seed_from_u64(9);
        let scenario = Scenario::default();
        ids.map(|task_id| {
            let genome = Variation::default().random_genome(&DEFAULT_LAYOUT, &mut rng);
            let plan = pulvinus_common::develop(&genome, scenario.environment, &scenario.caps)
                .expect("random genomes develop");
            (task_id, genome, plan)
        })
        .collect()
    }

    /// Queues tasks under `scenario` and the default physics.
    fn submit_under(scheduler: &Scheduler, scenario: &Scenario, tasks: &[(u64, Genome, BodyPlan)]) {
        scheduler.submit(
            scenario,
            &PhysicsSettings::default(),
            tasks.iter().map(|(id, g, p)| (*id, g, p)),
        );
    }

    /// Queues tasks under the default scenario and physics.
    fn submit(scheduler: &Scheduler, tasks: Vec<(u64, Genome, BodyPlan)>) {
        submit_under(scheduler, &Scenario::default(), &tasks);
    }

    type Inbox = mpsc::Receiver<ToWorker>;

    fn join(scheduler: &Scheduler, name: &str, slots: u32) -> (u64, Inbox) {
        let (sender, inbox) = mpsc::channel(1024);
        let w = scheduler.join(
            name.into(),
            name.into(),
            WorkerKind::Simulation,
            slots,
            sender,
        );
        (w, inbox)
    }

    fn request(scheduler: &Scheduler, w: u64, credits: u32) -> Result<(), Refusal> {
        scheduler.on_message(
            w,
            FromWorker::Request {
                free_slots: credits,
            },
        )
    }

    /// The answer an honest worker gives in these tests (valid for any task).
    fn honest(task_id: u64) -> wire::TaskResult {
        wire::TaskResult {
            task_id,
            evaluation: Some(wire::Evaluation::from(&Evaluation::failed(Status::Broken(
                format!("honest answer {task_id}"),
            )))),
            seconds: 0.01,
            trace: None,
        }
    }

    /// A result as the service hands it over: decoded at the edge.
    fn send(scheduler: &Scheduler, w: u64, r: wire::TaskResult) -> Result<(), Refusal> {
        scheduler.on_message(w, FromWorker::Result(result_check::decode(&r)))
    }

    /// Tasks the worker was sent and still holds, oldest first.
    fn held(scheduler: &Scheduler, w: u64) -> Vec<u64> {
        let state = scheduler.lock();
        let mut held: Vec<(u64, u64)> = state
            .workers
            .get(&w)
            .map_or(vec![], |x| x.leased.iter().map(|(&t, &n)| (n, t)).collect());
        held.sort_unstable();
        held.into_iter().map(|(_, t)| t).collect()
    }

    /// What a worker's inbox holds: `C<id>` for a run context, `T<id>@<context>` for a task.
    fn received(inbox: &mut Inbox) -> Vec<String> {
        let mut got = vec![];
        while let Ok(m) = inbox.try_recv() {
            match m {
                ToWorker::Context(c) => got.push(format!("C{}", c.id)),
                ToWorker::Task {
                    task_id,
                    context_id,
                    ..
                } => got.push(format!("T{task_id}@{context_id}")),
                ToWorker::Shutdown { .. } => {}
            }
        }
        got
    }

    /// A run's scenario and physics go to each worker once, before the
    /// first task under them; tasks carry only their genome.
    #[test]
    fn each_worker_is_sent_a_run_context_once() {
        let scheduler = Scheduler::new();
        let (a, mut ia) = join(&scheduler, "a", 3);
        submit(&scheduler, tasks(0..3));
        request(&scheduler, a, 3).unwrap();
        assert_eq!(received(&mut ia), ["C1", "T0@1", "T1@1", "T2@1"]);
        // Another run's tasks (another energy cost): its context, once.
        let other = Scenario {
            energy_cost: 8.0,
            ..Scenario::default()
        };
        submit_under(&scheduler, &other, &tasks(3..5));
        for t in 0..3 {
            send(&scheduler, a, honest(t)).unwrap();
        }
        request(&scheduler, a, 2).unwrap();
        assert_eq!(received(&mut ia), ["C2", "T3@2", "T4@2"]);
        // The first run's settings again: the same context, not resent.
        submit(&scheduler, tasks(5..6));
        send(&scheduler, a, honest(3)).unwrap();
        request(&scheduler, a, 1).unwrap();
        assert_eq!(received(&mut ia), ["T5@1"]);
        // A worker that joins later is sent what its tasks need.
        let (b, mut ib) = join(&scheduler, "b", 1);
        submit(&scheduler, tasks(6..7));
        request(&scheduler, b, 1).unwrap();
        assert_eq!(received(&mut ib), ["C1", "T6@1"]);
        check_invariant(&scheduler.lock());
    }

    /// On a paused clock: a task is re-issued to an idle worker only once
    /// it has run for STRAGGLER_AFTER, and never to a third.
    #[tokio::test(start_paused = true)]
    async fn a_straggler_is_reissued_after_its_time_and_once() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        submit(&scheduler, tasks(0..1));
        request(&scheduler, a, 1).unwrap();
        let (b, _ib) = join(&scheduler, "b", 1);
        let (c, _ic) = join(&scheduler, "c", 1);
        tokio::time::advance(STRAGGLER_AFTER - Duration::from_millis(10)).await;
        request(&scheduler, b, 1).unwrap();
        assert!(held(&scheduler, b).is_empty(), "too early to re-issue");
        tokio::time::advance(Duration::from_millis(20)).await;
        request(&scheduler, b, 0).unwrap();
        assert_eq!(held(&scheduler, b), [0], "re-issued once it ran too long");
        tokio::time::advance(STRAGGLER_AFTER).await;
        request(&scheduler, c, 1).unwrap();
        assert!(
            held(&scheduler, c).is_empty(),
            "at most {MAX_LEASES} leases"
        );
        // The first answer wins; the straggler's late one only frees its slot.
        send(&scheduler, b, honest(0)).unwrap();
        send(&scheduler, a, honest(0)).unwrap();
        let answers = scheduler.collect(&[0]).await;
        assert_eq!(answers[&0].worker, "b");
        check_invariant(&scheduler.lock());
    }

    /// On a paused clock: a worker that stops sending anything is dropped
    /// by the first sweep after HEARTBEAT_TIMEOUT, not before; a heartbeat
    /// keeps it; its task goes to the next worker.
    #[tokio::test(start_paused = true)]
    async fn a_silent_worker_is_dropped_at_its_heartbeat_timeout() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        submit(&scheduler, tasks(0..1));
        request(&scheduler, a, 1).unwrap();
        tokio::time::advance(HEARTBEAT_TIMEOUT - Duration::from_secs(1)).await;
        scheduler.sweep();
        assert_eq!(scheduler.workers(), 1);
        scheduler.on_message(a, FromWorker::Heartbeat).unwrap();
        tokio::time::advance(HEARTBEAT_TIMEOUT - Duration::from_secs(1)).await;
        scheduler.sweep();
        assert_eq!(scheduler.workers(), 1, "its heartbeat kept it");
        tokio::time::advance(Duration::from_secs(2)).await;
        scheduler.sweep();
        assert_eq!(scheduler.workers(), 0, "silent for longer than the timeout");
        assert_eq!(scheduler.lock().queue, [0], "its task is queued again");
        let (b, _ib) = join(&scheduler, "b", 1);
        request(&scheduler, b, 1).unwrap();
        assert_eq!(held(&scheduler, b), [0]);
        check_invariant(&scheduler.lock());
    }

    /// Each one-slot worker asks for two tasks (one to run, one held ready).
    #[test]
    fn ready_tasks_go_out_while_the_queue_is_long() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        let (b, _ib) = join(&scheduler, "b", 1);
        submit(&scheduler, tasks(0..10));
        request(&scheduler, a, 2).unwrap();
        request(&scheduler, b, 2).unwrap();
        assert_eq!(held(&scheduler, a).len(), 2);
        assert_eq!(held(&scheduler, b).len(), 2);
        assert_eq!(scheduler.lock().queue.len(), 6);
        check_invariant(&scheduler.lock());
    }

    /// Idle slots are those with no task held for them while nothing
    /// waits in the queue; a queued task makes none idle.
    #[test]
    fn idle_slots_are_free_slots_with_an_empty_queue() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 3);
        let (b, _ib) = join(&scheduler, "b", 2);
        assert_eq!(scheduler.idle_simulation_slots(), 5);
        submit(&scheduler, tasks(0..3));
        request(&scheduler, a, 3).unwrap();
        assert_eq!(held(&scheduler, a).len(), 3);
        assert_eq!(scheduler.idle_simulation_slots(), 2, "b's two");
        submit(&scheduler, tasks(3..10));
        request(&scheduler, b, 1).unwrap();
        assert!(!scheduler.lock().queue.is_empty());
        assert_eq!(scheduler.idle_simulation_slots(), 0, "tasks wait to go out");
        check_invariant(&scheduler.lock());
    }

    /// Near the end of a round a ready task could wait behind a long
    /// evaluation while another worker sits idle: only free slots are fed.
    #[test]
    fn the_last_tasks_of_a_round_go_only_to_free_slots() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        let (b, _ib) = join(&scheduler, "b", 1);
        scheduler.lock().workers.get_mut(&a).unwrap().free = 2;
        scheduler.lock().workers.get_mut(&b).unwrap().free = 2;
        submit(&scheduler, tasks(0..3));
        // Worker a takes one to run and, with 2 left for 2 slots, no more;
        // worker b takes one to run; the last waits for whoever frees first.
        assert_eq!(held(&scheduler, a).len(), 1);
        assert_eq!(held(&scheduler, b).len(), 1);
        assert_eq!(scheduler.lock().queue.len(), 1);
        assert_eq!(scheduler.lock().workers[&a].free, 1, "the credit is kept");
        check_invariant(&scheduler.lock());
    }

    /// A worker that dies was running its oldest task; the one it held
    /// ready did not take it down and is not charged for it.
    #[test]
    fn only_the_running_task_is_charged_for_a_lost_worker() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        submit(&scheduler, tasks(0..10));
        request(&scheduler, a, 2).unwrap();
        scheduler.lose_worker(a, "killed");
        let state = scheduler.lock();
        assert_eq!(state.tasks[&0].failures, 1);
        assert_eq!(state.tasks[&1].failures, 0);
        assert_eq!(
            state.queue.iter().take(3).copied().collect::<Vec<_>>(),
            [0, 1, 2]
        );
        check_invariant(&state);
    }

    /// When a straggler's copy is answered elsewhere, the straggler is still
    /// busy with it: its slot stays taken until its own late result.
    #[test]
    fn a_late_copy_keeps_its_slot_until_it_answers() {
        let scheduler = Scheduler::new();
        let (a, _ia) = join(&scheduler, "a", 1);
        let (b, _ib) = join(&scheduler, "b", 1);
        submit(&scheduler, tasks(0..1));
        request(&scheduler, a, 1).unwrap();
        {
            // Worker b got a copy of task 0 (as a straggler re-issue would).
            let mut state = scheduler.lock();
            state
                .tasks
                .get_mut(&0)
                .unwrap()
                .leases
                .push((b, Instant::now()));
            state.workers.get_mut(&b).unwrap().leased.insert(0, 99);
        }
        send(&scheduler, b, honest(0)).unwrap();
        assert_eq!(held(&scheduler, a), [0]);
        assert!(held(&scheduler, b).is_empty());
        // Worker a asks for a ready task; with the queue short it gets none,
        // because its slot is still taken by the late copy.
        submit(&scheduler, tasks(1..2));
        request(&scheduler, a, 1).unwrap();
        assert_eq!(held(&scheduler, a), [0]);
        // Its late result frees the slot (and is otherwise dropped).
        send(&scheduler, a, honest(0)).unwrap();
        assert!(held(&scheduler, a).is_empty());
        assert_eq!(scheduler.lock().answers.len(), 1, "the first answer wins");
        check_invariant(&scheduler.lock());
    }

    /// The finding this module was rewritten for: a refused result used to
    /// leave its task leased to a departed worker, and a second refusal
    /// left it unissuable for ever.
    #[test]
    fn a_refused_result_requeues_its_task_at_once() {
        let scheduler = Scheduler::new();
        let (honest_worker, _ih) = join(&scheduler, "honest", 1);
        submit(&scheduler, tasks(0..2));
        for attempt in 0..5 {
            let (rogue, _ir) = join(&scheduler, "rogue", 1);
            request(&scheduler, rogue, 1).unwrap();
            let task = held(&scheduler, rogue)[0];
            let mut lie = honest(task);
            lie.evaluation.as_mut().unwrap().fitness = 1e300;
            assert!(send(&scheduler, rogue, lie).is_err(), "attempt {attempt}");
            check_invariant(&scheduler.lock());
            assert!(scheduler.lock().queue.contains(&task), "requeued at once");
            assert!(!scheduler.lock().workers.contains_key(&rogue), "dropped");
        }
        // One rogue, however often it reconnects, is one worker: nothing failed.
        assert!(scheduler.lock().answers.is_empty());
        request(&scheduler, honest_worker, 1).unwrap();
        for _ in 0..2 {
            let task = held(&scheduler, honest_worker)[0];
            send(&scheduler, honest_worker, honest(task)).unwrap();
            request(&scheduler, honest_worker, 1).unwrap();
        }
        let state = scheduler.lock();
        assert!(state.tasks.is_empty(), "the round completed");
        assert!(state.answers.iter().all(|a| a.worker == "honest"));
    }

    /// Runs sharing the scheduler at once (a grid's concurrent cells) each
    /// collect their own answers; one's collect never takes another's.
    #[tokio::test(start_paused = true)]
    async fn concurrent_collectors_each_get_their_own_answers() {
        let scheduler = Scheduler::new();
        let (w, _inbox) = join(&scheduler, "a", 4);
        submit(&scheduler, tasks(0..2));
        submit(&scheduler, tasks(100..102));
        request(&scheduler, w, 4).unwrap();
        for task in held(&scheduler, w) {
            send(&scheduler, w, honest(task)).unwrap();
        }
        let both =
            async { tokio::join!(scheduler.collect(&[100, 101]), scheduler.collect(&[0, 1])) };
        let (second, first) = tokio::time::timeout(Duration::from_secs(60), both)
            .await
            .expect("each collect returns with its own answers");
        let ids = |m: &HashMap<u64, Answer>| {
            let mut k: Vec<u64> = m.keys().copied().collect();
            k.sort_unstable();
            k
        };
        assert_eq!(ids(&first), [0, 1]);
        assert_eq!(ids(&second), [100, 101]);
    }

    /// An answer wakes the collector of its run at once, not at the
    /// collector's half-second backstop; the collector of another run
    /// stays waiting; a collector gone leaves no one waiting.
    #[tokio::test(start_paused = true)]
    async fn an_answer_wakes_the_collector_of_its_run_at_once() {
        let scheduler = Scheduler::new();
        let (w, _inbox) = join(&scheduler, "a", 2);
        let other_run = 1 << RUN_TASK_SHIFT;
        submit(&scheduler, tasks(0..1));
        submit(&scheduler, tasks(other_run..other_run + 1));
        request(&scheduler, w, 2).unwrap();
        let started = Instant::now();
        let (ours, theirs) = (scheduler.clone(), scheduler.clone());
        let ours = tokio::spawn(async move { ours.collect(&[0]).await });
        let theirs = tokio::spawn(async move { theirs.collect(&[other_run]).await });
        tokio::task::yield_now().await;
        assert_eq!(scheduler.lock().waiting.len(), 2);
        send(&scheduler, w, honest(0)).unwrap();
        let answers = ours.await.unwrap();
        assert!(answers.contains_key(&0));
        assert!(
            started.elapsed() < Duration::from_millis(500),
            "woken after {:?}",
            started.elapsed()
        );
        assert!(!theirs.is_finished(), "the other run's answer is not in");
        assert_eq!(scheduler.lock().waiting.len(), 1, "ours left");
        theirs.abort();
        let _ = theirs.await;
        assert!(
            scheduler.lock().waiting.is_empty(),
            "a dropped collect leaves"
        );
    }

    /// What the dashboard lists: each worker's tasks done and failures,
    /// and those that left with why.
    #[test]
    fn the_roster_counts_each_worker_s_work_and_failures() {
        let scheduler = Scheduler::new();
        let (good, _ig) = join(&scheduler, "good", 2);
        submit(&scheduler, tasks(0..3));
        request(&scheduler, good, 2).unwrap();
        for task in held(&scheduler, good) {
            send(&scheduler, good, honest(task)).unwrap();
        }
        for _ in 0..2 {
            let (rogue, _ir) = join(&scheduler, "rogue", 1);
            request(&scheduler, rogue, 1).unwrap();
            let mut lie = honest(held(&scheduler, rogue)[0]);
            lie.evaluation.as_mut().unwrap().fitness = 1e300;
            assert!(send(&scheduler, rogue, lie).is_err());
        }
        let roster = scheduler.roster();
        assert_eq!(roster.len(), 3, "{roster:?}");
        let first = &roster[0];
        assert_eq!(
            (
                first.name.as_str(),
                first.kind,
                first.slots,
                first.done,
                first.failures
            ),
            ("good", "simulation", 2, 2, 0)
        );
        assert!(first.left.is_none() && first.seconds_since_heard < 60.0);
        for gone in &roster[1..] {
            assert_eq!(gone.name, "rogue");
            assert!(
                gone.left.as_deref().unwrap().contains("invalid result"),
                "{gone:?}"
            );
        }
        // Charged by name over its reconnections: the newest record says 2.
        assert_eq!(roster[1].failures, 2);
        assert_eq!(roster[2].failures, 1);
        assert_eq!(roster[1].holding, 0);
    }

    /// Worker `name` joins, answers task `task` (the next it is sent)
    /// honestly and leaves: an identity with an accepted result.
    fn prove(scheduler: &Scheduler, name: &str, task: u64) {
        let (w, _i) = join(scheduler, name, 1);
        request(scheduler, w, 1).unwrap();
        assert_eq!(held(scheduler, w), [task]);
        send(scheduler, w, honest(task)).unwrap();
        scheduler.lose_worker(w, "done");
    }

    #[test]
    fn a_task_that_takes_down_three_distinct_workers_fails() {
        let scheduler = Scheduler::new();
        let (_stays, _is) = join(&scheduler, "bystander", 1);
        submit(&scheduler, tasks(0..2));
        prove(&scheduler, "x", 0);
        for name in ["x", "y", "z"] {
            let (w, _i) = join(&scheduler, name, 1);
            request(&scheduler, w, 1).unwrap();
            assert_eq!(held(&scheduler, w), [1]);
            scheduler.lose_worker(w, "crashed");
            check_invariant(&scheduler.lock());
        }
        let state = scheduler.lock();
        assert_eq!(state.answers.len(), 2);
        let reason = state.answers[1].evaluation.status.reason().unwrap();
        assert!(reason.contains("took down 3 workers (x, y, z"), "{reason}");
    }

    /// Names prove nothing: three that never had a result accepted cannot
    /// fail a task between them.
    #[test]
    fn unproven_workers_cannot_fail_a_task() {
        let scheduler = Scheduler::new();
        let (_stays, _is) = join(&scheduler, "bystander", 1);
        submit(&scheduler, tasks(0..1));
        for name in ["x", "y", "z", "w"] {
            let (w, _i) = join(&scheduler, name, 1);
            request(&scheduler, w, 1).unwrap();
            assert_eq!(held(&scheduler, w), [0]);
            scheduler.lose_worker(w, "crashed");
            check_invariant(&scheduler.lock());
        }
        let state = scheduler.lock();
        assert!(state.answers.is_empty());
        assert_eq!(state.queue, [0]);
    }

    /// With one worker (restarted under its own name) that has answered
    /// other tasks, three crashes fail the task: there is no other worker
    /// to try.
    #[test]
    fn a_lone_worker_crashing_three_times_fails_the_task() {
        let scheduler = Scheduler::new();
        submit(&scheduler, tasks(0..3));
        prove(&scheduler, "local-0", 0);
        for crash in 0..3 {
            assert_eq!(scheduler.lock().answers.len(), 1, "crash {crash}");
            let (w, _i) = join(&scheduler, "local-0", 1);
            request(&scheduler, w, 1).unwrap();
            assert_eq!(held(&scheduler, w), [1]);
            scheduler.lose_worker(w, "aborted");
            check_invariant(&scheduler.lock());
        }
        assert_eq!(scheduler.lock().answers.len(), 2);
        assert_eq!(scheduler.lock().queue, [2]);
    }

    /// Found by the rogue-worker test: a lone client that sends garbage
    /// for a task before any other worker is connected had the task
    /// recorded as failed, "every connected worker failed it" holding for
    /// an empty set.
    #[test]
    fn a_lone_rogue_cannot_fail_a_task() {
        let scheduler = Scheduler::new();
        submit(&scheduler, tasks(0..1));
        for attempt in 0..5 {
            let (w, _i) = join(&scheduler, "rogue", 1);
            request(&scheduler, w, 1).unwrap();
            assert_eq!(held(&scheduler, w), [0], "attempt {attempt}");
            let mut garbage = honest(0);
            garbage.evaluation = None;
            assert!(send(&scheduler, w, garbage).is_err());
            check_invariant(&scheduler.lock());
        }
        assert!(scheduler.lock().answers.is_empty());
        // An honest worker then answers it.
        prove(&scheduler, "honest", 0);
        assert_eq!(scheduler.lock().answers.len(), 1);
        assert!(
            scheduler.lock().answers[0]
                .evaluation
                .status
                .reason()
                .unwrap()
                .contains("honest answer 0")
        );
    }

    /// Random events from honest and rogue workers; the invariant holds
    /// after each, and the run ends with only honest answers.
    #[test]
    fn no_sequence_of_worker_events_breaks_the_invariant_or_hangs() {
        let mut refused = 0;
        for seed in 0..20 {
            let mut rng = SeededRng::seed_from_u64(seed);
            let scheduler = Scheduler::new();
            let (honest_worker, _ih) = join(&scheduler, "honest", 2);
            let mut inboxes = vec![];
            let mut rogues: Vec<u64> = vec![];
            submit(&scheduler, tasks(0..12));
            for _ in 0..300 {
                match rng.random_range(0..9) {
                    0 => {
                        let name = if rng.random_bool(0.5) { "r1" } else { "r2" };
                        let (w, inbox) = join(&scheduler, name, rng.random_range(1..3));
                        inboxes.push(inbox);
                        rogues.push(w);
                    }
                    1 if !rogues.is_empty() => {
                        let w = rogues[rng.random_range(0..rogues.len())];
                        let _ = request(&scheduler, w, rng.random_range(1..4));
                    }
                    2 if !rogues.is_empty() => {
                        let w = rogues.swap_remove(rng.random_range(0..rogues.len()));
                        scheduler.lose_worker(w, "dropped its stream");
                    }
                    3 if !rogues.is_empty() => {
                        // Goes silent: the sweep finds it.
                        let w = rogues[rng.random_range(0..rogues.len())];
                        if let Some(x) = scheduler.lock().workers.get_mut(&w) {
                            x.last_seen = Instant::now() - 2 * HEARTBEAT_TIMEOUT;
                        }
                        scheduler.sweep();
                    }
                    4..=6 if !rogues.is_empty() => {
                        let w = rogues[rng.random_range(0..rogues.len())];
                        let task = held(&scheduler, w).first().copied().unwrap_or(5);
                        let mut lie = honest(task);
                        let e = lie.evaluation.as_mut().unwrap();
                        match rng.random_range(0..6) {
                            0 => e.fitness = f64::NAN,
                            1 => {
                                e.status = wire::Status::Ok as i32;
                                e.fitness = 1e300;
                            }
                            2 => {
                                e.status = wire::Status::Ok as i32;
                                e.movement_trace = vec![0.0; 3];
                            }
                            3 => lie.task_id += 1_000,
                            4 => lie.evaluation = None,
                            _ => {
                                // An honest-looking answer, then the same again.
                                let _ = send(&scheduler, w, lie.clone());
                            }
                        }
                        if send(&scheduler, w, lie).is_err() {
                            refused += 1;
                        }
                    }
                    7 => {
                        let _ = request(&scheduler, honest_worker, 1);
                    }
                    _ => {
                        if let Some(&task) = held(&scheduler, honest_worker).first() {
                            send(&scheduler, honest_worker, honest(task)).unwrap();
                        }
                    }
                }
                check_invariant(&scheduler.lock());
            }
            // The honest worker alone finishes the round.
            for _ in 0..100 {
                if scheduler.lock().tasks.is_empty() {
                    break;
                }
                for task in held(&scheduler, honest_worker) {
                    send(&scheduler, honest_worker, honest(task)).unwrap();
                }
                request(&scheduler, honest_worker, 2).unwrap();
                check_invariant(&scheduler.lock());
            }
            let state = scheduler.lock();
            assert!(state.tasks.is_empty(), "seed {seed}: the round hung");
            for a in &state.answers {
                let want = format!("honest answer {}", a.task_id);
                assert_eq!(
                    a.evaluation.status.reason(),
                    Some(want.as_str()),
                    "seed {seed}: task {} answered by {}",
                    a.task_id,
                    a.worker
                );
            }
        }
        assert!(refused > 200, "the rogues were refused {refused} times");
    }
}
