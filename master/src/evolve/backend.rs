//! Where a run's simulations happen, behind one trait: threads of this
//! process ([`Threads`]), worker processes through the cluster's scheduler
//! ([`Cluster`]), or, in tests, a stand-in that answers at once
//! ([`StandIn`]). The run develops the genomes, answers repeats
//! from its cache and hands a backend only what must be simulated.

use super::run::RunConfig;
use crate::cluster::Scheduler;
use pulvinus_common::scenario::{Evaluation, Status};
use pulvinus_common::text::count;
use pulvinus_common::{BodyPlan, Genome};
use std::collections::HashSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// One robot to simulate: its candidate's id, its genome and the body it
/// developed into under the run's scenario.
pub struct Job<'a> {
    pub id: u64,
    pub genome: &'a Genome,
    pub plan: &'a BodyPlan,
}

/// What a backend answers for a job.
#[derive(Clone, Debug)]
pub struct Done {
    pub evaluation: Evaluation,
    /// Wall time its worker spent on it, s.
    pub seconds: f64,
    /// Who ran it, for the store.
    pub worker: String,
}

/// Evaluates the jobs of a run's round.
pub trait Backend: Send + Sync {
    /// A job of the round being prepared, handed over as soon as it is
    /// known: a backend that runs jobs elsewhere may start it at once
    /// (the cluster queues it for its workers). `evaluate` is then called
    /// with every job of the round, those started included.
    fn start(&self, _config: &RunConfig, _job: &Job<'_>) {}
    /// One answer per job, in job order, each evaluated under `config`.
    fn evaluate(&self, config: &RunConfig, jobs: &[Job<'_>]) -> Vec<Done>;
    /// Where evaluations run, e.g. "2 workers", for logs and summaries.
    fn describe(&self) -> String;
    /// How many evaluations it can run at once now (a cluster's connected
    /// simulation workers' slots): what a grid's automatic concurrency
    /// fills.
    fn slots(&self) -> usize {
        1
    }
    /// Of those, how many have nothing to run now and nothing waiting for
    /// them: a grid's automatic concurrency adds cells while this stays
    /// above 0. A backend whose slots are its own threads (filled by each
    /// round it is given) says 0.
    fn idle_slots(&self) -> usize {
        0
    }
    /// The cluster behind this backend, if it is one (a run validated on
    /// hardware serves its task through it).
    fn cluster(&self) -> Option<&Cluster> {
        None
    }
}

/// Threads of this process, simulating in turn from a shared queue.
pub struct Threads(pub usize);

impl Backend for Threads {
    fn slots(&self) -> usize {
        self.0.max(1)
    }

    fn evaluate(&self, config: &RunConfig, jobs: &[Job<'_>]) -> Vec<Done> {
        let next = AtomicUsize::new(0);
        let slots: Vec<Mutex<Option<Done>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..self.0.clamp(1, jobs.len().max(1)) {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(i) else { break };
                        let start = Instant::now();
                        let evaluation =
                            pulvinus_worker::evaluate(job.plan, &config.scenario, &config.physics);
                        *slots[i].lock().expect("slot") = Some(Done {
                            evaluation,
                            seconds: start.elapsed().as_secs_f64(),
                            worker: "local".into(),
                        });
                    }
                });
            }
        });
        slots
            .into_iter()
            .map(|s| s.into_inner().expect("slot").expect("every job evaluated"))
            .collect()
    }

    fn describe(&self) -> String {
        count(self.0 as u64, "thread")
    }
}

/// Worker processes over gRPC, through the scheduler.
#[derive(Clone)]
pub struct Cluster {
    pub runtime: tokio::runtime::Handle,
    pub scheduler: Scheduler,
    /// The tasks queued by [`Backend::start`] and not yet collected (runs
    /// sharing the pool have distinct task ids).
    pub started: Arc<Mutex<HashSet<u64>>>,
}

impl Cluster {
    pub fn new(runtime: tokio::runtime::Handle, scheduler: Scheduler) -> Cluster {
        Cluster {
            runtime,
            scheduler,
            started: Arc::default(),
        }
    }
}

impl Backend for Cluster {
    fn start(&self, config: &RunConfig, job: &Job<'_>) {
        self.scheduler.submit(
            &config.scenario,
            &config.physics,
            [(job.id, job.genome, job.plan)],
        );
        self.started.lock().expect("started").insert(job.id);
    }

    fn evaluate(&self, config: &RunConfig, jobs: &[Job<'_>]) -> Vec<Done> {
        let ids: Vec<u64> = jobs.iter().map(|j| j.id).collect();
        let unstarted: Vec<&Job<'_>> = {
            let mut started = self.started.lock().expect("started");
            jobs.iter().filter(|j| !started.remove(&j.id)).collect()
        };
        self.scheduler.submit(
            &config.scenario,
            &config.physics,
            unstarted.iter().map(|j| (j.id, j.genome, j.plan)),
        );
        let mut answers = self.runtime.block_on(self.scheduler.collect(&ids));
        ids.iter()
            .map(|id| match answers.remove(id) {
                Some(a) => Done {
                    evaluation: a.evaluation,
                    seconds: a.seconds,
                    worker: a.worker,
                },
                None => Done {
                    evaluation: Evaluation::failed(Status::Failed(
                        "the scheduler returned no answer".into(),
                    )),
                    seconds: 0.0,
                    worker: "none".into(),
                },
            })
            .collect()
    }

    fn describe(&self) -> String {
        count(self.scheduler.workers() as u64, "worker")
    }

    fn slots(&self) -> usize {
        self.scheduler.simulation_slots()
    }

    fn idle_slots(&self) -> usize {
        self.scheduler.idle_simulation_slots()
    }

    fn cluster(&self) -> Option<&Cluster> {
        Some(self)
    }
}

/// A stand-in for tests of what lies around evaluation (the GA's folding,
/// the store, resume, the cache): it answers at once, without physics, a
/// fitness that is a fixed function of the body (so repeats of a phenotype
/// agree, as real evaluations do), and counts what it was asked.
#[derive(Default)]
pub struct StandIn {
    pub evaluated: AtomicUsize,
}

impl StandIn {
    /// The stand-in's fitness of a body under a run's settings: its
    /// phenotype key (what the simulator would read) folded into [0, 1).
    pub fn fitness(config: &RunConfig, plan: &BodyPlan) -> f64 {
        let key = super::run::phenotype_key(plan, &config.scenario, &config.physics);
        let bits = u64::from_le_bytes(key[..8].try_into().expect("8 bytes"));
        (bits >> 11) as f64 / (1u64 << 53) as f64
    }
}

impl Backend for StandIn {
    fn evaluate(&self, config: &RunConfig, jobs: &[Job<'_>]) -> Vec<Done> {
        self.evaluated.fetch_add(jobs.len(), Ordering::Relaxed);
        jobs.iter()
            .map(|j| {
                let fitness = Self::fitness(config, j.plan);
                Done {
                    evaluation: Evaluation {
                        status: Status::Ok,
                        fitness,
                        light: fitness,
                        energy: 0.0,
                        angular_movement: 0.0,
                        movement_trace: vec![],
                    },
                    seconds: 0.0,
                    worker: "stand-in".into(),
                }
            })
            .collect()
    }

    fn describe(&self) -> String {
        "a stand-in".into()
    }
}
