//! Supervision as a pure state machine: when to start, restart (with
//! backoff), declare hung, or give up on each process. It holds no process
//! and reads no clock: the launcher feeds it what happened and when, and
//! carries out the actions it returns. Unit-tested without processes.

use std::time::{Duration, Instant};

use skelstream_protocol::StageId;

/// When to restart and when to give up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    /// First restart delay after a crash, doubled on each crash in a row.
    pub backoff: Duration,
    pub max_backoff: Duration,
    /// No sign of life for this long: hung.
    pub hang_timeout: Duration,
    /// A process that ran this long before it exited starts a new streak.
    pub stable_after: Duration,
    /// Crashes in a row after which supervision gives up.
    pub max_streak: u32,
}

impl Policy {
    pub fn from_config(l: &skelstream_runtime::config::Launcher) -> Self {
        Policy {
            backoff: Duration::from_millis(l.restart_backoff_ms),
            max_backoff: Duration::from_millis(l.restart_max_ms),
            hang_timeout: Duration::from_millis(l.hang_timeout_ms),
            stable_after: Duration::from_secs(10),
            max_streak: 8,
        }
    }

    /// The delay before the restart after `streak` crashes in a row.
    pub fn backoff_after(&self, streak: u32) -> Duration {
        let doubled = self
            .backoff
            .saturating_mul(1 << (streak.max(1) - 1).min(16));
        doubled.min(self.max_backoff)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Not started yet.
    Idle,
    Running {
        pid: u32,
        /// Its newest sign of life (its start at first).
        alive_at: Instant,
        started: Instant,
    },
    /// Exited; to be started again at this time.
    Waiting { restart_at: Instant },
}

#[derive(Debug, Clone, Copy)]
struct Proc {
    id: StageId,
    state: State,
    restarts: u32,
    streak: u32,
    hangs: u32,
}

/// What the launcher must do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Start the process again (as incarnation `restarts`).
    Restart { stage: StageId, restarts: u32 },
    /// It showed no sign of life for the hang timeout: SIGKILL it (its
    /// exit then restarts it).
    KillHung {
        stage: StageId,
        pid: u32,
        silent: Duration,
    },
}

/// What an exit leads to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Restarted after this delay.
    RestartIn(Duration),
    /// Crashed this many times in a row: supervision gives up.
    GiveUp { streak: u32 },
}

pub struct Supervisor {
    policy: Policy,
    procs: Vec<Proc>,
}

impl Supervisor {
    /// Supervises `processes` (each once).
    pub fn new(policy: Policy, processes: &[StageId]) -> Self {
        Supervisor {
            policy,
            procs: processes
                .iter()
                .map(|&id| Proc {
                    id,
                    state: State::Idle,
                    restarts: 0,
                    streak: 0,
                    hangs: 0,
                })
                .collect(),
        }
    }

    fn get(&mut self, s: StageId) -> &mut Proc {
        self.procs
            .iter_mut()
            .find(|p| p.id == s)
            .unwrap_or_else(|| panic!("{s} is not supervised"))
    }

    pub fn processes(&self) -> impl Iterator<Item = StageId> + '_ {
        self.procs.iter().map(|p| p.id)
    }

    pub fn restarts(&self, s: StageId) -> u32 {
        self.procs
            .iter()
            .find(|p| p.id == s)
            .map_or(0, |p| p.restarts)
    }

    pub fn hangs(&self, s: StageId) -> u32 {
        self.procs.iter().find(|p| p.id == s).map_or(0, |p| p.hangs)
    }

    /// The pid of a running process.
    pub fn pid(&self, s: StageId) -> Option<u32> {
        match self.procs.iter().find(|p| p.id == s)?.state {
            State::Running { pid, .. } => Some(pid),
            _ => None,
        }
    }

    /// `s` was started as `pid`.
    pub fn started(&mut self, s: StageId, pid: u32, now: Instant) {
        self.get(s).state = State::Running {
            pid,
            alive_at: now,
            started: now,
        };
    }

    /// `pid` of `s` showed a sign of life (a metrics snapshot) at `at`. A
    /// sign from another pid (a dead incarnation's late snapshot) is not
    /// one of the running process.
    pub fn alive(&mut self, s: StageId, pid: u32, at: Instant) {
        if let State::Running {
            pid: p, alive_at, ..
        } = &mut self.get(s).state
            && *p == pid
            && at > *alive_at
        {
            *alive_at = at;
        }
    }

    /// The running process of `s` exited at `now`.
    pub fn exited(&mut self, s: StageId, now: Instant) -> Exit {
        let policy = self.policy;
        let p = self.get(s);
        if let State::Running { started, .. } = p.state
            && now.duration_since(started) > policy.stable_after
        {
            p.streak = 0;
        }
        p.streak += 1;
        if p.streak > policy.max_streak {
            p.state = State::Idle;
            return Exit::GiveUp { streak: p.streak };
        }
        let delay = policy.backoff_after(p.streak);
        p.state = State::Waiting {
            restart_at: now + delay,
        };
        Exit::RestartIn(delay)
    }

    /// What is due at `now`: restarts whose backoff has passed, and hung
    /// processes to kill. A hung process is not declared hung again before
    /// another hang timeout has passed (it gets the time to die).
    pub fn tick(&mut self, now: Instant) -> Vec<Action> {
        let hang = self.policy.hang_timeout;
        let mut actions = Vec::new();
        for p in &mut self.procs {
            match &mut p.state {
                State::Waiting { restart_at } if now >= *restart_at => {
                    p.restarts += 1;
                    p.state = State::Idle;
                    actions.push(Action::Restart {
                        stage: p.id,
                        restarts: p.restarts,
                    });
                }
                State::Running { pid, alive_at, .. } if now.duration_since(*alive_at) > hang => {
                    p.hangs += 1;
                    actions.push(Action::KillHung {
                        stage: p.id,
                        pid: *pid,
                        silent: now.duration_since(*alive_at),
                    });
                    *alive_at = now;
                }
                _ => {}
            }
        }
        actions
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: StageId = StageId::Skeleton;

    fn policy() -> Policy {
        Policy {
            backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(1000),
            hang_timeout: Duration::from_millis(5000),
            stable_after: Duration::from_secs(10),
            max_streak: 8,
        }
    }

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    /// A crash loop backs off 100, 200, 400, 800, then 1000 ms (the cap),
    /// restarts only once the delay has passed, and gives up after the 8th
    /// crash in a row. Seen failing with the shift off by one (200 ms
    /// first).
    #[test]
    fn crash_loops_back_off_then_give_up() {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(policy(), &[S]);
        let mut now = t0;
        sup.started(S, 1, now);
        let mut delays = Vec::new();
        for k in 1..=8 {
            now += Duration::from_millis(5);
            let Exit::RestartIn(d) = sup.exited(S, now) else {
                panic!("gave up after {k}")
            };
            delays.push(d.as_millis());
            assert!(sup.tick(now + d - Duration::from_millis(1)).is_empty());
            now += d;
            assert_eq!(
                sup.tick(now),
                [Action::Restart {
                    stage: S,
                    restarts: k
                }]
            );
            assert!(sup.tick(now).is_empty(), "one restart per exit");
            sup.started(S, 100 + k, now);
        }
        assert_eq!(delays, [100, 200, 400, 800, 1000, 1000, 1000, 1000]);
        assert_eq!(sup.exited(S, now), Exit::GiveUp { streak: 9 });
        assert_eq!(sup.restarts(S), 8);
    }

    /// A process that ran for longer than `stable_after` starts a new
    /// streak: its next restart is again after the first delay. Seen
    /// failing with the streak never reset.
    #[test]
    fn a_stable_run_resets_the_streak() {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(policy(), &[S]);
        sup.started(S, 1, t0);
        assert_eq!(
            sup.exited(S, ms(t0, 10)),
            Exit::RestartIn(Duration::from_millis(100))
        );
        sup.tick(ms(t0, 110));
        sup.started(S, 2, ms(t0, 110));
        assert_eq!(
            sup.exited(S, ms(t0, 120)),
            Exit::RestartIn(Duration::from_millis(200))
        );
        sup.tick(ms(t0, 320));
        sup.started(S, 3, ms(t0, 320));
        assert_eq!(
            sup.exited(S, ms(t0, 20_000)),
            Exit::RestartIn(Duration::from_millis(100))
        );
    }

    /// A process silent for the hang timeout is killed once; signs of life
    /// from its pid keep it alive, those of another pid do not; it is not
    /// declared hung again before another timeout. Seen failing with the
    /// pid check removed (a dead incarnation's late snapshot kept a hung
    /// process alive).
    #[test]
    fn silence_is_a_hang_and_only_the_live_pid_counts() {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(policy(), &[StageId::Source, S]);
        sup.started(S, 7, t0);
        sup.started(StageId::Source, 8, t0);
        sup.alive(S, 7, ms(t0, 4000));
        sup.alive(StageId::Source, 8, ms(t0, 4000));
        assert!(sup.tick(ms(t0, 8000)).is_empty(), "alive at 4 s");
        sup.alive(S, 99, ms(t0, 8500));
        sup.alive(StageId::Source, 8, ms(t0, 8500));
        let a = sup.tick(ms(t0, 9100));
        assert_eq!(
            a,
            [Action::KillHung {
                stage: S,
                pid: 7,
                silent: Duration::from_millis(5100)
            }]
        );
        assert!(sup.tick(ms(t0, 9200)).is_empty(), "killed once");
        assert_eq!(sup.hangs(S), 1);
        assert_eq!(sup.hangs(StageId::Source), 0);
        // The kill makes it exit; it is restarted like a crash.
        assert!(matches!(sup.exited(S, ms(t0, 9300)), Exit::RestartIn(_)));
        assert_eq!(sup.pid(S), None);
    }
}
