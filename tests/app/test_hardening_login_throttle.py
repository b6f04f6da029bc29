"""Log-in throttling (issue #15, defect 3): attempts are counted before the password is
checked, so parallel guesses cannot beat the limit; limits per account+address, per address,
and a slower one per account, so nobody can lock an account out with five guesses."""

from __future__ import annotations

import re
import threading

import httpx

from app.security import RateLimiter


def test_parallel_guesses_are_counted_before_the_check(live_server):
    from tests.live_server import add_user

    base, server = live_server
    add_user(server.data_dir, "victim", "annotator", "the-right-password")
    with httpx.Client(base_url=base) as c:
        page = c.get("/login")
        token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
        cookies = dict(c.cookies)
    statuses: list[int] = []
    lock = threading.Lock()
    go = threading.Barrier(30)

    def guess(i: int) -> None:
        with httpx.Client(base_url=base, cookies=cookies, timeout=60) as c:
            go.wait()
            r = c.post("/login", data={"username": "victim", "password": f"guess-{i}",
                                       "csrf_token": token})
        with lock:
            statuses.append(r.status_code)

    threads = [threading.Thread(target=guess, args=(i,)) for i in range(30)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(statuses) == [400] * 5 + [429] * 25, statuses


def test_the_right_password_works_from_another_address():
    rl = RateLimiter(5, 60.0)
    for _ in range(5):
        assert rl.attempt("alice", "10.0.0.66") == 0
    assert rl.attempt("alice", "10.0.0.66") > 0          # the guesser is stopped
    assert rl.attempt("alice", "10.0.0.7") == 0           # alice from her desk is not
    rl.succeeded("alice", "10.0.0.7")
    assert rl.attempt("alice", "10.0.0.7") == 0


def test_many_addresses_on_one_account_hit_the_slower_account_limit():
    rl = RateLimiter(5, 60.0)
    n = 0
    while rl.attempt("alice", f"addr{n // 5}") == 0:
        n += 1
        assert n < 1000
    assert n == 100                                        # 20 x 5 in 10 windows
    wait = rl.attempt("alice", "fresh-address")
    assert 0 < wait <= 600


def test_success_takes_the_attempt_back():
    rl = RateLimiter(5, 60.0)
    for _ in range(50):                                    # a busy shared address, all good
        assert rl.attempt(f"user{_ % 7}", "office") == 0
        rl.succeeded(f"user{_ % 7}", "office")
    assert rl.attempt("someone", "office") == 0
