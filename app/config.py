"""Server settings (pydantic-settings): defaults < DBAP_* environment variables < `dbap serve` flags."""
from __future__ import annotations

import importlib.util
import re
import os
from pathlib import Path
from typing import Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.robot.target import RobotTarget

WILDCARD_HOSTS = ("0.0.0.0", "::", "")  # bind addresses that mean "every interface"
# What app/api/notify.py can send: by default the events that need a human, on request the rest.
HUMAN_EVENTS = ("reset_due", "robot_lost", "run_failed", "run_stuck")
NOTIFY_EVENTS = (*HUMAN_EVENTS, "reset_acknowledged", "robot_back", "run_finished", "auto_resets")
WEB_DIR = Path(__file__).resolve().parents[1] / "web"  # the browser UI, top-level web/ (the layout card); served from the checkout


def split_urls(value: str | None) -> list[str]:
    """DBAP_NOTIFY's URLs: separated by whitespace, or by commas before the next scheme://."""
    parts = re.split(r"\s+|,\s*(?=[A-Za-z][A-Za-z0-9+.-]*://)", value or "")
    return [p for p in (p.strip().rstrip(",") for p in parts) if p]


class RobotDeclaration(BaseModel):
    """A robot the operator declares (docs/robot.md): where its robot server listens and its token,
    given inline or, better, as a file readable only by the supervisor's user."""

    model_config = ConfigDict(extra="forbid")

    address: str = Field(pattern=r"^[A-Za-z0-9_.:\[\]-]+:[0-9]{1,5}$", max_length=300,
                         description="host:port of its `dbap robot serve`")
    token: SecretStr | None = Field(None, description="the robot token (prefer token_file)")
    token_file: Path | None = Field(None, description="a file holding the robot token on its first line")

    @model_validator(mode="after")
    def _one_token(self) -> "RobotDeclaration":
        if (self.token is None) == (self.token_file is None):
            raise ValueError("give the robot's token as exactly one of token or token_file")
        return self

    def target(self, name: str) -> RobotTarget:
        """Resolved for a run's worker; a token file that cannot be read is a ValueError naming it."""
        if self.token is not None:
            return RobotTarget(name, self.address, self.token.get_secret_value())
        try:
            token = self.token_file.read_text().splitlines()[0].strip()
        except (OSError, IndexError) as e:
            raise ValueError(f"robot {name!r}: cannot read its token from {self.token_file}: {e}") from None
        return RobotTarget(name, self.address, token)


MAX_DEFAULT_CONCURRENCY = 4  # without DBAP_MAX_CONCURRENT_RUNS, never more runs at once than this


def usable_cores() -> int:
    """The cores this process may run on (its affinity, which a container's cpuset narrows)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_concurrency(torch_threads: int) -> int:
    """Runs that train at once when the operator does not say: one core kept for the API, viser and the
    database, each run's worker given its torch threads; 1 on a 2-core machine, at most 4."""
    return max(1, min(MAX_DEFAULT_CONCURRENCY, (usable_cores() - 1) // max(1, torch_threads)))


class Settings(BaseSettings):
    """Everything `dbap serve` can be told. The embedded default is a SQLite file under var/."""

    # hide_input_in_errors: a refused setting (a notification URL, a robot token) is not echoed to the terminal
    model_config = SettingsConfigDict(env_prefix="DBAP_", extra="ignore", hide_input_in_errors=True)

    db_url: str = Field("sqlite:///var/dbap.sqlite", description="SQLAlchemy database URL (DBAP_DB_URL)")
    db_busy_timeout_s: float = Field(10.0, gt=0, le=600, description="how long a write waits for another "
                                     "process's lock on the SQLite file before it is retried (DBAP_DB_BUSY_TIMEOUT_S)")
    storage_retry_s: float = Field(60.0, ge=0, le=3600, description="how long a run's event that cannot be stored "
                                   "(database locked, pool exhausted) is retried, training held meanwhile, before "
                                   "the run fails with the reason (DBAP_STORAGE_RETRY_S)")
    host: str = Field("127.0.0.1", description="bind address; loopback by default")
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Field(Path("var"), description="run work dirs (checkpoints)")
    cache_dir: Path = Field(Path("var/cache"), description="generated demonstrations (by elements and seed) and pretrained policies (pretrained/)")
    viser: bool = Field(True, description="start the viser 3D view beside the API")
    viser_port: int = Field(8080, ge=1, le=65535)
    viser_url: str | None = Field(None, max_length=2048, description="where browsers reach the 3D view, for the "
                                  "run page's link (DBAP_VISER_URL; default: http://<host>:<viser port>/)")
    allowed_hosts: str = Field("", max_length=4096, description="comma-separated host names this server answers "
                               "to besides 127.0.0.1, localhost and --host (DBAP_ALLOWED_HOSTS); other Host "
                               "headers get 400, against DNS rebinding")
    notify: str | None = Field(None, max_length=8192, description="apprise URLs, separated by spaces (DBAP_NOTIFY: "
                               "ntfy://TOPIC, tgram://BOT_TOKEN/CHAT_ID, slack://..., discord://..., "
                               "mailto://USER:PASSWORD@gmail.com, json://HOST/PATH, ...): each is told of the "
                               "events in notify_events; unset: none (app/api/notify.py)")
    notify_url: str | None = Field(None, max_length=2048, pattern=r"^https?://", description="POST the events in "
                                   "notify_events as JSON here (DBAP_NOTIFY_URL: a webhook of your own; each body "
                                   "has an event_id to drop duplicates on); unset: none")
    notify_events: str = Field(",".join(HUMAN_EVENTS), max_length=512, description="what is "
                               "sent (DBAP_NOTIFY_EVENTS, comma-separated): by default what needs a human (a reset "
                               "or setup of a run without auto_reset / auto_setup, the robot unreachable, a run "
                               "failed or stuck); also reset_acknowledged, robot_back, run_finished, auto_resets")
    notify_deadline_s: float = Field(10.0, gt=0, le=10, description="how long one notification's delivery may take "
                                     "in all, retries included (DBAP_NOTIFY_DEADLINE_S)")
    notify_stuck_s: float = Field(1800.0, ge=0, le=7 * 86400, description="a running run that shows nothing new for "
                                  "this long is notified as stuck (DBAP_NOTIFY_STUCK_S; 0: never)")
    max_concurrent_runs: int | None = Field(None, ge=1, le=64, description="runs that train at once; the rest "
                                            "queue (DBAP_MAX_CONCURRENT_RUNS; unset: chosen from the machine, "
                                            "`default_concurrency`)")
    executor: Literal["local", "ray"] = Field("local", description="where runs train (DBAP_EXECUTOR): `local`, a "
                                              "worker process of the server's; `ray`, a Ray actor on a cluster")
    ray_address: str | None = Field(None, max_length=2048, description="the Ray cluster for `executor=ray` "
                                    "(DBAP_RAY_ADDRESS, e.g. ray://head:10001 or auto); unset: a local Ray")
    torch_threads: int = Field(1, ge=1, le=256, description="torch intra-op threads, so training leaves CPU to the API")
    run_cores: int | None = Field(None, ge=1, le=256, description="cores one run may use: its play on that many "
                                  "processes, every update split over two (DBAP_RUN_CORES; 1: every phase on one core, the paper's serial loop; "
                                  "unset: the usable cores shared by max_concurrent_runs)")
    auth_reads: bool = Field(False, description="require the operator token for reads too (DBAP_AUTH_READS); "
                             "state changes always need it")
    max_body_bytes: int = Field(64 * 1024, ge=1024, le=16 * 1024 * 1024, description="larger request bodies get 413")
    web_dir: Path = Field(WEB_DIR, description="the browser UI's static files, served at /")
    datasets_dir: Path | None = Field(None, description="the only folder a run's `dataset` may name a file in, "
                                      "and where uploads go (default: data_dir/datasets, i.e. var/datasets)")
    max_exports_per_client: int = Field(2, ge=1, le=64, description="exports one client (its operator token, "
                                        "else its address) may download at once; more get 429 with Retry-After")
    max_exports: int = Field(4, ge=1, le=256, description="exports all clients may download at once (each holds a "
                             "temporary zip until it is read)")
    export_stall_s: float = Field(60.0, gt=0, le=3600, description="an export whose client takes no bytes for this "
                                  "long is ended, giving its slot back (DBAP_EXPORT_STALL_S)")
    max_streams_per_client: int = Field(16, ge=1, le=1024, description="event streams (GET /api/events) one client "
                                        "(its operator token, else its address) may hold open; more get 429")
    max_streams: int = Field(64, ge=1, le=4096, description="event streams all clients may hold open at once, "
                             "however many addresses they come from (DBAP_MAX_STREAMS); more get 429, and a "
                             "dashboard refused one polls instead")
    stream_stall_s: float = Field(60.0, gt=0, le=3600, description="an event stream whose client takes no bytes "
                                  "for this long is ended, giving its slot back (DBAP_STREAM_STALL_S)")
    replays_per_minute: int = Field(30, ge=1, le=10_000, description="replay links (GET …/episodes/{n}/replay) one "
                                    "client may follow a minute; more get 429 with Retry-After")
    replays_per_minute_in_all: int = Field(120, ge=1, le=100_000, description="replay links all clients together "
                                           "may follow a minute (DBAP_REPLAYS_PER_MINUTE_IN_ALL)")
    max_dataset_bytes: int = Field(1024**3, ge=1024, le=64 * 1024**3, description="larger dataset uploads get 413")
    robots: dict[str, RobotDeclaration] = Field(default_factory=dict, description="the robots runs may practise "
                                                "on, by name (DBAP_ROBOTS, JSON: {\"kitchen\": {\"address\": "
                                                "\"127.0.0.1:50051\", \"token_file\": \"var/robot.token\"}}); "
                                                "a run names one, never an address (docs/robot.md)")

    @field_validator("notify")
    @classmethod
    def _apprise_urls(cls, v: str | None) -> str | None:
        """Refuse at start-up a URL apprise cannot use (named masked), not at the first reset."""
        urls = split_urls(v)
        if urls:
            import apprise  # only for a server with DBAP_NOTIFY set

            for url in urls:
                if apprise.Apprise.instantiate(url) is None:
                    raise ValueError(f"apprise cannot use the {url.split('://', 1)[0]}:// URL given (the URL forms "
                                     "of each service: https://github.com/caronc/apprise/wiki)")
        return v

    @field_validator("notify_events")
    @classmethod
    def _known_events(cls, v: str) -> str:
        unknown = sorted({e.strip() for e in v.split(",") if e.strip()} - set(NOTIFY_EVENTS))
        if unknown:
            raise ValueError(f"unknown notification event(s) {unknown}; known: {', '.join(NOTIFY_EVENTS)}")
        return v

    @model_validator(mode="after")
    def _concurrency(self) -> "Settings":
        if self.max_concurrent_runs is None:
            # not marked as set (model_fields_set): `concurrency_reason` tells a chosen default from a setting
            object.__setattr__(self, "max_concurrent_runs", default_concurrency(self.torch_threads))
        return self

    @property
    def cores_per_run(self) -> int:
        """What a run's worker is given (app.assembly.build_loop's `cores`)."""
        return self.run_cores or max(1, usable_cores() // self.max_concurrent_runs)

    @property
    def concurrency_reason(self) -> str:
        """Why this many runs train at once, in the operator's words (the run page of a queued run says it)."""
        if "max_concurrent_runs" in self.model_fields_set:
            return "set by DBAP_MAX_CONCURRENT_RUNS"
        return (f"chosen from this machine: {usable_cores()} cores, one kept for the API and the 3D view, "
                f"{self.torch_threads} per run (DBAP_TORCH_THREADS), at most {MAX_DEFAULT_CONCURRENCY}")

    @field_validator("executor")
    @classmethod
    def _ray_installed(cls, v: str) -> str:
        """Refuse at start-up, not at the first run (find_spec does not import Ray)."""
        if v == "ray" and importlib.util.find_spec("ray") is None:
            raise ValueError("DBAP_EXECUTOR=ray needs Ray, the optional extra: pip install 'dbap[ray]'")
        return v

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def trusted_hosts(self) -> list[str]:
        """The Host header values (port aside) requests may carry. A wildcard bind address names no host,
        so a server on 0.0.0.0 answers other machines only under the names in allowed_hosts."""
        own = [] if self.host in WILDCARD_HOSTS else [self.host]
        extra = [h.strip() for h in self.allowed_hosts.split(",") if h.strip()]
        return list(dict.fromkeys(["127.0.0.1", "localhost", *own, *extra]))

    @property
    def viser_hosts(self) -> list[str]:
        """The hosts the 3D view answers (app/viz/trusted.py): the API's, and the one its configured URL names."""
        named = urlsplit(self.viser_url).hostname if self.viser_url else None
        return list(dict.fromkeys([*self.trusted_hosts, *([named] if named else [])]))

    @property
    def viser_origins(self) -> list[str]:
        """The pages besides the 3D view's own port that may open its websocket: the origin its
        configured URL names (a proxy in front, https), if one is configured."""
        if not self.viser_url:
            return []
        parts = urlsplit(self.viser_url)
        return [f"{parts.scheme}://{parts.netloc}"]

    @property
    def browser_host(self) -> str:
        """The host a browser on this machine is sent to, for the dashboard and the 3D view alike:
        one host, so a sign-in (kept per origin) holds on every page the server prints or links."""
        return "localhost" if self.host in WILDCARD_HOSTS else self.host

    @property
    def dashboard_url(self) -> str:
        """The dashboard's address for a browser on this machine (notifications link a run's page)."""
        return f"http://{self.browser_host}:{self.port}/"

    def viser_address(self, port: int) -> str:
        """The 3D view's URL for a browser, never taken from a request (a request's Host is the client's word)."""
        return self.viser_url or f"http://{self.browser_host}:{port}/"

    @property
    def datasets_folder(self) -> Path:
        return self.datasets_dir if self.datasets_dir is not None else self.data_dir / "datasets"
