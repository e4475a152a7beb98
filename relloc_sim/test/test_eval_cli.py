"""``evaluate`` CLI and reports on bags with known estimation errors."""

from __future__ import annotations

import json
import math
import os
import subprocess

import numpy as np
import pytest

from relloc_sim.bag.typestore import get_relloc_typestore
from relloc_sim.bag.writer import BagWriter
from relloc_sim.eval import cli
from relloc_sim.eval.bagio import load_run, pair_truths
from relloc_sim.eval.metrics import errors
from relloc_sim.eval.report import markdown_table, write_json
from relloc_sim.eval.tum import read_tum

DT, N = 0.1, 120


def _world(t: np.ndarray, rid: int) -> tuple[np.ndarray, np.ndarray]:
    """World poses of robot ``rid``: circles of different radius and phase."""
    r, ph = 1.0 + rid, 0.7 * rid
    p = np.column_stack([r * np.cos(0.1 * t + ph), r * np.sin(0.1 * t + ph), 0 * t])
    return p, 0.1 * t + ph + math.pi / 2


def _write_run_bag(path, seed: int, sigma=(0.05, 0.05, 0.0, 0.02), report_scale=1.0):
    """Bag with /truth/robot{1,2,3} and /robot1/relloc/relative_poses estimating 2 and 3.

    Estimates are the truth plus N(0, diag σ²) errors; the reported covariance is
    ``report_scale`` · diag σ² (z variance 0: planar estimator).
    """
    ts = get_relloc_typestore()
    T = ts.types
    H, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    Point, Quat, Pose = (
        T['geometry_msgs/msg/Point'],
        T['geometry_msgs/msg/Quaternion'],
        T['geometry_msgs/msg/Pose'],
    )
    PoseCov, TwistCov = (
        T['geometry_msgs/msg/PoseWithCovariance'],
        T['geometry_msgs/msg/TwistWithCovariance'],
    )
    Twist, Vec = T['geometry_msgs/msg/Twist'], T['geometry_msgs/msg/Vector3']
    Odom, RP, RPA = (
        T['nav_msgs/msg/Odometry'],
        T['relloc_msgs/msg/RelativePose'],
        T['relloc_msgs/msg/RelativePoseArray'],
    )
    rng = np.random.default_rng(seed)
    t = 100.0 + np.arange(N) * DT
    zero_twist = TwistCov(
        twist=Twist(linear=Vec(x=0.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)),
        covariance=np.zeros(36),
    )

    def pose(x, y, z, yaw):
        return Pose(
            position=Point(x=float(x), y=float(y), z=float(z)),
            orientation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        )

    def header(tk, frame):
        ns = round(tk * 1e9)
        return H(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    world = {rid: _world(t, rid) for rid in (1, 2, 3)}
    var = np.square(sigma)
    cov6 = np.zeros((6, 6))
    cov6[[0, 1, 2, 5], [0, 1, 2, 5]] = var * report_scale
    with BagWriter(path) as w:
        for k, tk in enumerate(t):
            ns = round(tk * 1e9)
            for rid, (p, yaw) in world.items():
                msg = Odom(
                    header=header(tk, 'world'),
                    child_frame_id=f'robot{rid}/base_link',
                    pose=PoseCov(pose=pose(*p[k], yaw[k]), covariance=np.zeros(36)),
                    twist=zero_twist,
                )
                w.write(f'/truth/robot{rid}', 'nav_msgs/msg/Odometry', ns, msg)
            poses = []
            p1, y1 = world[1][0][k], world[1][1][k]
            for rid in (2, 3):
                d = world[rid][0][k] - p1
                c, s = math.cos(y1), math.sin(y1)
                rel = np.array(
                    [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2], world[rid][1][k] - y1]
                )
                rel += rng.normal(size=4) * np.asarray(sigma)
                poses.append(
                    RP(
                        target_id=rid,
                        child_frame_id=f'robot{rid}/base_stabilized',
                        pose=PoseCov(pose=pose(*rel), covariance=cov6.reshape(-1).copy()),
                        twist=zero_twist,
                        status=1,
                        weight=1.0,
                    )
                )
            w.write(
                '/robot1/relloc/relative_poses',
                'relloc_msgs/msg/RelativePoseArray',
                ns,
                RPA(header=header(tk, 'robot1/base_stabilized'), observer_id=1, poses=poses),
            )
    return path


def test_bag_to_series_recovers_injected_errors(tmp_path):
    bag = _write_run_bag(tmp_path / 'run', seed=1)
    estimates, world = load_run(bag)
    assert sorted(estimates) == [(1, 2), (1, 3)] and sorted(world) == [1, 2, 3]
    data = pair_truths(estimates, world)
    est, truth = data[(1, 2)]
    assert len(est) == N and est.P.shape == (N, 4, 4)
    assert est.P[0] == pytest.approx(np.diag([0.0025, 0.0025, 0.0, 0.0004]))
    err = errors(est, truth)
    assert len(err) == N
    # the injected errors: σ = 0.05 m in x, y, 0.02 rad in θ, z exact
    assert np.std(err.e[:, 0]) == pytest.approx(0.05, rel=0.2)
    assert np.std(err.e[:, 3]) == pytest.approx(0.02, rel=0.2)
    assert np.max(np.abs(err.e[:, 2])) < 1e-9


def test_evaluate_single_bag_outputs(tmp_path, capsys):
    bag = _write_run_bag(tmp_path / 'run', seed=2)
    out = tmp_path / 'out'
    assert cli.main([str(bag), '--out', str(out), '--tum', '--pos-tol', '0.3']) == 0
    report = json.loads((out / 'metrics.json').read_text())
    assert report['mode'] == 'single' and list(report['estimators']) == ['filters']
    filters = report['estimators']['filters']
    assert filters['topics'] == ['/robot1/relloc/relative_poses']
    pairs = {(p['observer'], p['target']): p for p in filters['pairs']}
    assert set(pairs) == {(1, 2), (1, 3)}
    p12 = pairs[(1, 2)]
    assert p12['accuracy']['rmse_x'] == pytest.approx(0.05, rel=0.25)
    assert p12['accuracy']['three_sigma_x'] == pytest.approx(0.15, rel=1e-6)
    assert p12['consistency']['dof'] == 3  # z not estimated
    assert p12['consistency']['consistent'] is True
    assert p12['convergence_time'] == pytest.approx(0.0)
    purity = filters['purity']['1']
    assert purity['purity'] == 1.0 and purity['label_match'] == 1.0
    assert purity['targets_tracked'] == [2, 3]
    md = (out / 'metrics.md').read_text()
    printed = capsys.readouterr().out
    assert '| 1→2 |' in md and '| 1→3 |' in md
    tables = md.split('\n## ')[0]  # the estimator tables, printed as the demo prints them
    assert tables.startswith('## relative_pose_node (IEKF') and tables in printed
    assert 'RMSE: whole run; conv.: from t_conv' in tables
    assert 'x RMSE conv. [mm]' in md  # the per-component table says which RMSE it is
    for name in ('errors_1_2.png', 'errors_1_3.png', 'nees_1_2.png', 'trajectories_1.png'):
        data = (out / 'plots' / 'filters' / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 5000
    assert (out / 'summary.png').read_bytes()[:4] == b'\x89PNG'
    t, p, th = read_tum(out / 'tum' / 'filters' / 'est_1_2.txt')
    est, _ = pair_truths(*load_run(bag))[(1, 2)]
    assert t == pytest.approx(est.t) and p == pytest.approx(est.p, abs=1e-6)
    assert np.max(np.abs(np.angle(np.exp(1j * (th - est.theta))))) < 1e-6
    t_truth, _, _ = read_tum(out / 'tum' / 'filters' / 'truth_1_2.txt')
    assert t_truth.size == N


def test_evaluate_monte_carlo_over_bags_flags_overconfidence(tmp_path, capsys):
    good = [_write_run_bag(tmp_path / f'good{s}', seed=10 + s) for s in range(5)]
    bad = [_write_run_bag(tmp_path / f'bad{s}', seed=20 + s, report_scale=0.2) for s in range(5)]
    results = {}
    for name, bags in (('good', good), ('bad', bad)):
        out = tmp_path / f'mc_{name}'
        assert cli.main([*map(str, bags), '--out', str(out), '--no-plots']) == 0
        results[name] = json.loads((out / 'metrics.json').read_text())
    err = capsys.readouterr().err
    assert '5/5 runs' in err  # progress bar on stderr
    for name, expect in (('good', True), ('bad', False)):
        rep = results[name]
        assert rep['mode'] == 'monte_carlo' and len(rep['bags']) == 5
        assert list(rep['estimators']) == ['filters']
        for pair in rep['estimators']['filters']['pairs']:
            assert pair['runs'] == 5
            assert pair['consistency']['n_runs'] == 5
            assert pair['consistency']['consistent'] is expect, (name, pair['consistency'])
    anees_bad = results['bad']['estimators']['filters']['pairs'][0]['consistency']['anees']
    assert anees_bad == pytest.approx(3 / 0.2, rel=0.2)


def test_runner_mode_and_seed_parsing(tmp_path):
    assert cli.parse_seeds('0-3,7, 9') == [0, 1, 2, 3, 7, 9]
    assert cli.parse_pair('2:5') == (2, 5)
    out = tmp_path / 'mc'
    rc = cli.main(
        [
            '--runner',
            'relloc_sim.eval.synthetic:run',
            '--seeds',
            '0-7',
            '--out',
            str(out),
            '--no-plots',
        ]
    )
    assert rc == 0
    rep = json.loads((out / 'metrics.json').read_text())
    assert rep['runner'] == 'relloc_sim.eval.synthetic:run'
    runner = rep['estimators']['runner']
    assert runner['seeds'] == list(range(8))
    assert all(p['consistency']['consistent'] for p in runner['pairs'])


def test_report_json_and_markdown_handle_nan(tmp_path):
    path = write_json(
        tmp_path / 'x.json', {(1, 2): float('nan'), 'a': np.float64(2.5), 'b': np.arange(3)}
    )
    assert json.loads(path.read_text()) == {'1->2': None, 'a': 2.5, 'b': [0, 1, 2]}
    row = {
        'observer': 1,
        'target': 2,
        'convergence_time': float('nan'),
        'accuracy_after_convergence': {'rmse_x': 0.001},
        'consistency': {'anees': 3.0, 'dof': 3, 'anees_bounds': [0.2, 9.3], 'consistent': True},
    }
    md = markdown_table([row], 'T')
    assert md.startswith('## T') and '| 1→2 | 1 | — | 1.0 |' in md


def test_installed_evaluate_executable(tmp_path):
    bag = _write_run_bag(tmp_path / 'run', seed=3)
    prefix = os.environ.get('RELLOC_ROOT', os.getcwd())
    exe = os.path.join(prefix, 'install', 'relloc_sim', 'lib', 'relloc_sim', 'evaluate')
    if not os.path.exists(exe):
        pytest.skip(f'{exe} not installed (run scripts/setup.sh)')
    res = subprocess.run(
        [exe, str(bag), '--out', str(tmp_path / 'o'), '--no-plots'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert '| 1→2 |' in res.stdout
