"""Server settings (pydantic-settings): defaults < DBAP_* environment variables < `dbap serve` flags."""
from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

WEB_DIR = Path(__file__).resolve().parents[1] / "web"  # the browser UI, top-level web/ (the layout card); served from the checkout


class Settings(BaseSettings):
    """Everything `dbap serve` can be told. The embedded default is a SQLite file under var/."""

    model_config = SettingsConfigDict(env_prefix="DBAP_", extra="ignore")

    db_url: str = Field("sqlite:///var/dbap.sqlite", description="SQLAlchemy database URL (DBAP_DB_URL)")
    host: str = Field("127.0.0.1", description="bind address; loopback by default (issue 7)")
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Field(Path("var"), description="run work dirs (checkpoints)")
    cache_dir: Path = Field(Path("var/cache"), description="generated demonstrations (by elements and seed) and pretrained policies (pretrained/)")
    viser: bool = Field(True, description="start the viser 3D view beside the API")
    viser_port: int = Field(8080, ge=1, le=65535)
    max_concurrent_runs: int = Field(1, ge=1, le=64, description="runs that train at once; the rest queue")
    torch_threads: int = Field(1, ge=1, le=256, description="torch intra-op threads, so training leaves CPU to the API")
    auth_reads: bool = Field(False, description="require the operator token for reads too (DBAP_AUTH_READS); "
                             "state changes always need it")
    max_body_bytes: int = Field(64 * 1024, ge=1024, le=16 * 1024 * 1024, description="larger request bodies get 413")
    web_dir: Path = Field(WEB_DIR, description="the browser UI's static files, served at /")

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"
