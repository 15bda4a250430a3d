//! The cross-process tests, as one test binary (one link, one startup,
//! shared fixtures from the `pulvinus_tests` library): the real binaries
//! run on loopback as a user runs them.
//! - [`cli`]: flags, help, bad input, the commands on one genome;
//! - [`run`]: runs, resume, determinism across workers and faults;
//! - [`cluster`]: remote workers, TLS, tokens, rogue and stalled workers;
//! - [`experiment`]: grids, their manifest, resume;
//! - [`report`]: reports and the pandas example;
//! - [`hardware`]: the hardware worker on a virtual bus, validation;
//! - [`animate`]: the episode's page in a real browser, and its GIF;
//! - [`dashboard`]: `run --dashboard` and `serve` in a real browser;
//! - [`hosts`]: a master and three worker hosts in network namespaces,
//!   one host's link cut mid-run (needs root: `--ignored`);
//! - [`browser`]: chromium, headless, for the pages above.

mod animate;
mod browser;
mod cli;
mod cluster;
mod dashboard;
mod experiment;
mod hardware;
mod hosts;
mod report;
mod run;
