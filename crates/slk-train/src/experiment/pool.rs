//! The one worker pool of the experiment, on rayon: results over a job list in the list's
//! order (so the bits do not depend on the threads), on a fixed number of threads, an error
//! stopping the jobs not yet started.

use rayon::prelude::*;

use crate::error::{Error, Result};

/// Maps `f` over `jobs` on `threads` workers (0: one per core), results in the jobs' order;
/// on an error the jobs not yet started are skipped and an error of a failed job is returned.
pub(super) fn par_map<T: Sync, R: Send>(
    threads: usize,
    jobs: &[T],
    f: impl Fn(&T) -> Result<R> + Sync,
) -> Result<Vec<R>> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(Error::Threads)?;
    // One job per task, taken in the list's order by each worker: what a worker holds at once
    // stays one job, and the jobs that share data run close together.
    let f = &f;
    pool.install(|| jobs.par_iter().with_max_len(1).map(f).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_keep_the_jobs_order_on_any_number_of_threads_and_errors_stop_the_map() {
        let jobs: Vec<u64> = (0..50).collect();
        for threads in [0, 1, 2, 7] {
            let out = par_map(threads, &jobs, |&j| Ok(j * j)).unwrap();
            assert_eq!(out, jobs.iter().map(|j| j * j).collect::<Vec<_>>(), "{threads} threads");
        }
        let e = par_map(2, &jobs, |&j| if j == 13 { Err(Error::Data(format!("job {j}"))) } else { Ok(j) });
        assert!(matches!(e, Err(Error::Data(m)) if m == "job 13"));
        assert!(par_map(2, &[] as &[u8], |_| Ok(())).unwrap().is_empty());
    }
}
