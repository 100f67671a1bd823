"""Rate limits on login and upload (the ``limits`` package, moving windows).

The counters live in ``AFOGAIT_RATE_LIMIT_STORAGE`` (default: the broker's Redis when the
broker is Redis, so every API process shares them; ``memory://`` otherwise, per process).
When the storage is unreachable the limiter lets requests through (fail open) and logs it: the
request then meets the real outage (503) or succeeds, a rate limit never turns into a 500.
"""

from __future__ import annotations

import logging
import math
import time

from limits import RateLimitItem, parse
from limits.storage import storage_from_string
from limits.strategies import MovingWindowRateLimiter

from app.api.problems import ApiError
from app.settings import Settings

log = logging.getLogger("afogait.ratelimit")


class RateLimiter:
    def __init__(self, settings: Settings) -> None:
        url = settings.rate_limit_storage or (
            settings.effective_broker_url
            if settings.effective_broker_url.startswith(("redis://", "rediss://"))
            else "memory://"
        )
        options: dict[str, float | str | bool] = {}
        if url.startswith(("redis://", "rediss://")):
            # one prefix per queue: test runs and deployments sharing a Redis stay apart
            options = {
                "key_prefix": f"afogait-limits-{settings.queue}",
                "socket_connect_timeout": 1,
                "socket_timeout": 1,
            }
        self.storage = storage_from_string(url, **options)
        self.limiter = MovingWindowRateLimiter(self.storage)
        self.login_per_account = parse(settings.login_rate_limit)
        self.login_per_ip = parse(settings.login_ip_rate_limit)
        self.upload_per_device = parse(settings.upload_rate_limit)
        self.simulate_per_user = parse(settings.simulate_rate_limit)

    def _hit(self, item: RateLimitItem, *keys: str) -> None:
        try:
            allowed = self.limiter.hit(item, *keys)
        except Exception as exc:  # storage down: fail open
            log.warning("rate-limit storage unavailable (%s); request let through", type(exc))
            return
        if allowed:
            return
        try:
            reset = self.limiter.get_window_stats(item, *keys).reset_time
            retry_after = max(1, math.ceil(reset - time.time()))
        except Exception:
            retry_after = item.get_expiry()
        raise ApiError(
            429,
            f"too many requests: the limit is {item}; retry in {retry_after} s",
            headers={"Retry-After": str(retry_after)},
        )

    def login(self, *, client_ip: str | None, account: str) -> None:
        """Per client address, and per (address, account) so one account cannot be sprayed."""
        ip = client_ip or "unknown"
        self._hit(self.login_per_ip, "login-ip", ip)
        self._hit(self.login_per_account, "login", ip, account.strip().lower()[:320])

    def upload(self, *, device_id: str) -> None:
        self._hit(self.upload_per_device, "upload", device_id)

    def simulate(self, *, user_id: str) -> None:
        self._hit(self.simulate_per_user, "simulate", user_id)
