"""The batch driver that search, material fitting and the dataset share: chunking, failure rows, progress."""

from warp_cloth.executors import BatchDriver, InProcessExecutor


def test_chunks_are_consecutive_and_keyed_groups_keep_their_first_order():
    assert BatchDriver.chunk(range(5), 2) == [[0, 1], [2, 3], [4]]
    assert BatchDriver.chunk(range(5), None) == [[0, 1, 2, 3, 4]]
    assert BatchDriver.chunk([], 3) == []
    jobs = [("b", 0), ("a", 1), ("b", 2), ("b", 3), ("a", 4)]
    assert BatchDriver.chunk(jobs, 2, key=lambda job: job[0]) == [[("b", 0), ("b", 2)], [("b", 3)],
                                                                  [("a", 1), ("a", 4)]]


def test_a_failed_batch_becomes_one_failure_row_per_job_and_the_others_finish(capsys):
    def work(batch):
        if 3 in batch:
            raise RuntimeError("boom")
        return [job * 10 for job in batch]

    driver = BatchDriver(None, "cpu")
    assert isinstance(driver.executor, InProcessExecutor) and driver.device == "cpu"
    batches = driver.chunk(range(6), 2)
    out = list(driver.run(work, batches, failed=lambda job, reason: (job, reason), progress=("testing", "job"),
                          done=4))
    assert [batch for batch, _ in out] == batches
    assert out[0][1] == [0, 10] and out[2][1] == [40, 50]
    assert out[1][1] == [(2, "its batch failed: RuntimeError: boom"), (3, "its batch failed: RuntimeError: boom")]
    assert "10/10" in capsys.readouterr().err  # the bar counts the 4 done before and the 6 run
