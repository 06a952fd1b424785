"""Who may use the cluster: ``fjr sweep``/``fjr tune`` on a mutual-TLS Dask scheduler, and the plain-tcp warning."""

import argparse
from pathlib import Path

import pytest

from fjr_control.batch.engine import exposure_warning, is_loopback
from fjr_control.cli import main
from fjr_control.commands.scheduler import cluster_from_args

RIG = Path(__file__).resolve().parents[2] / "config" / "rig_1khz.yaml"
TUNE = [
    "--duration",
    "0.3",
    "--window",
    "0.1",
    "--perturbations",
    "1",
    "--batch",
    "2",
    "--max-clipped",
    "1",
    "--budget",
    "2",
]
GRID = ["--periods", "1e-3", "--lambda", "80", "120", "--eta", "50", "--gamma", "500", "--duration", "0.4"]


def sweep_args(tmp_path, name, *extra):
    csv = tmp_path / f"{name}.csv"
    return [
        "sweep",
        str(RIG),
        *GRID,
        "--window",
        "0.2",
        "--csv",
        str(csv),
        "--png",
        str(tmp_path / f"{name}.png"),
        *extra,
    ]


@pytest.mark.parametrize(
    ("address", "warned"),
    [
        ("tcp://10.0.0.5:8786", True),
        ("10.0.0.5:8786", True),  # no scheme is tcp to Dask
        ("tcp://cluster.lab:8786", True),  # a name is not resolved: it may be anywhere
        ("tcp://0.0.0.0:8786", True),
        ("TCP://192.168.1.2:8786", True),
        ("tcp://127.0.0.1:8786", False),
        ("tcp://127.3.4.5:8786", False),
        ("tcp://localhost:8786", False),
        ("tcp://[::1]:8786", False),
        ("tls://10.0.0.5:8786", False),
        ("tls://cluster.lab:8786", False),
    ],
)
def test_a_plain_tcp_scheduler_off_loopback_is_named(address, warned):
    text = exposure_warning(address)
    assert (text is not None) is warned
    if warned:
        assert "\n" not in text and address in text and "tls://" in text


def test_loopback_is_the_loopback_addresses_and_localhost_only():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("LOCALHOST")
    assert not is_loopback("10.0.0.1") and not is_loopback("") and not is_loopback("rig-pc")


def namespace(scheduler=None, ca=None, cert=None, key=None):
    return argparse.Namespace(scheduler=scheduler, tls_ca_file=ca, tls_cert=cert, tls_key=key)


def test_the_command_warns_in_one_line_of_a_plain_tcp_scheduler_off_loopback(capsys):
    assert cluster_from_args(namespace("tcp://10.0.0.5:8786")) == ("tcp://10.0.0.5:8786", None)
    err = capsys.readouterr().err
    assert err.startswith("fjr: warning: ") and err.count("\n") == 1
    assert cluster_from_args(namespace("tcp://127.0.0.1:8786")) == ("tcp://127.0.0.1:8786", None)
    assert cluster_from_args(namespace()) == (None, None)
    assert capsys.readouterr().err == ""


def test_tls_files_without_a_tls_scheduler_are_refused(tmp_path, capsys):
    pem = tmp_path / "a.pem"
    pem.write_text("x")
    cases = [
        (["--tls-ca-file", str(pem), "--tls-cert", str(pem)], "need --scheduler"),
        (["--scheduler", "tcp://127.0.0.1:1", "--tls-ca-file", str(pem), "--tls-cert", str(pem)], "tls://"),
        (["--scheduler", "tls://127.0.0.1:1", "--tls-cert", str(pem)], "--tls-ca-file"),
        (
            ["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", str(pem), "--tls-cert", str(tmp_path / "no.pem")],
            "no such file",
        ),
    ]
    for extra, reason in cases:
        assert main(sweep_args(tmp_path, "refused", *extra)) == 2, extra
        err = capsys.readouterr().err
        assert err.startswith("fjr: error: ") and reason in err and err.count("\n") == 1, err
    assert not (tmp_path / "refused.csv").exists()


@pytest.mark.slow  # a temporary CA and two sweeps: seconds
def test_sweep_and_tune_on_a_tls_cluster_give_the_in_process_results_and_a_client_without_certificates_is_refused(
    tmp_path, capsys
):
    # Mutual TLS on loopback: a temporary CA signs the scheduler's, the workers' and the client's certificates.
    from distributed import LocalCluster
    from distributed.security import Security

    security = Security.temporary()
    files = {"ca": security.tls_ca_file, "cert": security.tls_client_cert, "key": security.tls_client_key}
    for name, pem in files.items():
        assert pem.startswith("-----BEGIN")
        (tmp_path / f"{name}.pem").write_text(pem)
    tls = ["--tls-ca-file", str(tmp_path / "ca.pem"), "--tls-cert", str(tmp_path / "cert.pem")]
    tls += ["--tls-key", str(tmp_path / "key.pem")]
    assert main(sweep_args(tmp_path, "local")) == 0
    assert main(["tune", str(RIG), *TUNE, "--report", str(tmp_path / "tune_local")]) == 0
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        host="127.0.0.1",
        security=security,
        dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        capsys.readouterr()
        assert main(sweep_args(tmp_path, "tls", "--scheduler", address, *tls)) == 0
        assert "run_chunk" in cluster.scheduler.task_prefixes  # it ran there, not in this call
        tune = ["tune", str(RIG), *TUNE, "--report", str(tmp_path / "tune_tls"), "--scheduler", address, *tls]
        assert main(tune) == 0
        assert "warning" not in capsys.readouterr().err
        # No certificates (none given, none in Dask's configuration): one clear line, nothing written.
        assert main(sweep_args(tmp_path, "anonymous", "--scheduler", address)) == 2
        err = capsys.readouterr().err
        assert "needs TLS certificates" in err and err.count("\n") == 1
    assert (tmp_path / "tls.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    trials = [(tmp_path / name / "trials.csv").read_bytes() for name in ("tune_local", "tune_tls")]
    assert trials[0] == trials[1] and trials[0].count(b"\n") == 3  # a header and the two trials
    assert not (tmp_path / "anonymous.csv").exists()
