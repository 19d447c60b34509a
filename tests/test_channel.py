"""marl_irs.channel against values derived independently from DESIGN.md §2 and Tang et al.

The references below are plain per-element numpy float64 loops written from the formulas
(element positions, cos(theta) = dz / d, F = cos^3, beta = rho0 (d/d0)^-delta, g = p alpha^2 F F
beta beta / sigma^2, R = B log2(1 + g)); they never call the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from marl_irs.channel import (
    LOG_CEIL,
    ChannelParams,
    additive_weight_factors,
    element_phases,
    element_weights,
    far_field_log_error_bound,
    log_element_snr,
    los_phase,
    pattern_gain,
    quantize_phase,
    rates_from_weights,
    served_weight,
    train_rates,
)

BW = 20e6
SPEED_OF_LIGHT_MPS = 299_792_458.0
DTYPES = [torch.float32, torch.float64]
# float32 results are compared with a float64 reference evaluated at the float32-rounded inputs
RTOL = {torch.float32: 1e-5, torch.float64: 1e-11}


# ----------------------------------------------------------------------------------------
# independent references
# ----------------------------------------------------------------------------------------
def ref_offsets(nx: int, ny: int, dx: float, dy: float) -> np.ndarray:
    out = []
    for i in range(nx):
        for j in range(ny):  # flat index n = i * ny + j
            out.append(((i - (nx - 1) / 2) * dx, (j - (ny - 1) / 2) * dy, 0.0))
    return np.array(out)


def ref_snr(bs, uavs, trains, p: ChannelParams) -> np.ndarray:
    """g[n, m] for one scenario (bs [3], uavs [U, 3], trains [M, 3]) from DESIGN.md §2, or, for
    pathloss="tang", from Tang et al.'s per-cell free-space term."""
    bs, uavs, trains = (np.asarray(a, dtype=np.float64) for a in (bs, uavs, trains))
    p_w = 10 ** ((p.tx_power_dbm - 30) / 10)
    s2_w = 10 ** ((p.noise_power_dbm - 30) / 10)
    rho0 = 10 ** (p.rho0_db / 10)
    q = p.pattern_exponent
    off = ref_offsets(p.nx, p.ny, p.dx_m, p.dy_m)
    out = np.zeros((len(uavs) * len(off), len(trains)))
    for u, c in enumerate(uavs):
        for k, o in enumerate(off):
            pos = c + o
            d_b = np.linalg.norm(pos - bs)
            cos_b = (pos[2] - bs[2]) / d_b
            for m, t in enumerate(trains):
                d_t = np.linalg.norm(pos - t)
                cos_t = (pos[2] - t[2]) / d_t
                f = (max(cos_b, 0.0) ** q) * (max(cos_t, 0.0) ** q)
                if p.pathloss == "tang":
                    gain = (
                        10 ** (p.gain_tx_dbi / 10)
                        * 10 ** (p.gain_rx_dbi / 10)
                        * numeric_pattern_gain(q)
                        * p.dx_m
                        * p.dy_m
                        * p.wavelength_m**2
                        * p.alpha**2
                        / (64 * math.pi**3 * d_b**2 * d_t**2)
                    )
                else:
                    gain = (
                        p.alpha**2
                        * rho0
                        * (d_b / p.d0_m) ** (-p.delta_bu)
                        * rho0
                        * (d_t / p.d0_m) ** (-p.delta_ut)
                    )
                out[u * len(off) + k, m] = p_w * f * gain / s2_w
    return out


def ref_rate(g: np.ndarray, bandwidth: float = BW) -> np.ndarray:
    return bandwidth * np.log1p(g) / math.log(2.0)  # log1p: g ~ 1e-7..1e-13 here


def numeric_pattern_gain(q: float, n: int = 4001) -> float:
    """G = 4 pi / (int_0^{2 pi} int_0^{pi/2} cos^q(t) sin(t) dt dphi), by Simpson's rule."""
    t = np.linspace(0.0, math.pi / 2, n)  # n odd
    f = np.cos(t) ** q * np.sin(t)
    h = t[1] - t[0]
    integral = 2 * math.pi * h / 3 * float(f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())
    return 4 * math.pi / integral


def as_t(x, dtype):
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def rounded(x, dtype) -> np.ndarray:
    """x as the code sees it: rounded to dtype."""
    return as_t(x, dtype).double().numpy()


def random_geometries(rng: np.random.Generator, b: int, u: int, m: int):
    bs = np.stack([rng.uniform(0, 1100, b), rng.uniform(0, 700, b), rng.uniform(0, 30, b)], -1)
    uav = np.stack(
        [rng.uniform(0, 1100, (b, u)), rng.uniform(0, 700, (b, u)), rng.uniform(50, 350, (b, u))],
        -1,
    )
    tr = np.stack(
        [rng.uniform(-2000, 3000, (b, m)), rng.uniform(-10, 0, (b, m)), np.zeros((b, m))], -1
    )
    return bs, uav, tr


# hand-picked geometries (bs, uavs, trains): the paper's SU position, a UAV over the track, a
# UAV far out, a low UAV at grazing angles, two UAVs on either side of the BS
GEOMETRIES = [
    (
        (550, 350, 0),
        [(550, 175, 100)],
        [(-1200, 0, 0), (2300, -10, 0), (-800, 0, 0), (1900, -10, 0)],
    ),
    ((550, 350, 0), [(550, 175, 100)], [(300, 0, 0), (800, -10, 0), (700, 0, 0), (400, -10, 0)]),
    ((550, 350, 0), [(420, 5, 300)], [(400, 0, 0), (450, -10, 0), (-300, 0, 0)]),
    ((0, 0, 0), [(1000, 700, 50)], [(3000, -10, 0), (-2000, 0, 0)]),
    (
        (550, 350, 10),
        [(300, 200, 100), (800, 200, 100)],
        [(0, 0, 0), (550, 0, 0), (1100, -10, 0), (600, -5, 0)],
    ),
]


# ----------------------------------------------------------------------------------------
# element_weights vs the reference
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["additive", "coherent"])
@pytest.mark.parametrize("geo", range(len(GEOMETRIES)))
def test_element_weights_match_reference_unbatched(geo, model, dtype):
    bs, uavs, trains = GEOMETRIES[geo]
    p = ChannelParams()
    g = ref_snr(rounded(bs, dtype), rounded(uavs, dtype), rounded(trains, dtype), p)
    want = ref_rate(g) if model == "additive" else np.sqrt(g)
    got = element_weights(as_t(bs, dtype), as_t(uavs, dtype), as_t(trains, dtype), p, model)
    assert got.dtype == dtype
    assert got.shape == (len(uavs) * 100, len(trains))
    assert torch.isfinite(got).all()
    np.testing.assert_allclose(got.double().numpy(), want, rtol=RTOL[dtype], atol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["additive", "coherent"])
@pytest.mark.parametrize("b,u,m", [(3, 1, 4), (70, 1, 4), (45, 3, 5)])
def test_element_weights_match_reference_batched(b, u, m, model, dtype):
    # b * u = 3 (per-row layout), 70 and 135 (row-blocked layout, rows padded to 32)
    rng = np.random.default_rng(b * 100 + u)
    bs, uav, tr = random_geometries(rng, b, u, m)
    p = ChannelParams(nx=6, ny=5, dx_m=0.02)
    got = (
        element_weights(as_t(bs, dtype), as_t(uav, dtype), as_t(tr, dtype), p, model)
        .double()
        .numpy()
    )
    assert got.shape == (b, u * 30, m)
    bs_r, uav_r, tr_r = rounded(bs, dtype), rounded(uav, dtype), rounded(tr, dtype)
    for k in range(b):
        g = ref_snr(bs_r[k], uav_r[k], tr_r[k], p)
        want = ref_rate(g) if model == "additive" else np.sqrt(g)
        np.testing.assert_allclose(got[k], want, rtol=RTOL[dtype], atol=0)


def test_batched_equals_unbatched_and_broadcasts():
    rng = np.random.default_rng(7)
    bs, uav, tr = random_geometries(rng, 80, 2, 3)
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    batched = element_weights(t(bs), t(uav), t(tr))
    for k in (0, 33, 79):
        single = element_weights(t(bs[k]), t(uav[k]), t(tr[k]))
        torch.testing.assert_close(batched[k], single, rtol=1e-12, atol=0)
    # an unbatched BS broadcasts against batched UAVs and trains; extra leading dims work
    shared = element_weights(t(bs[0]), t(uav), t(tr))
    torch.testing.assert_close(
        shared[5], element_weights(t(bs[0]), t(uav[5]), t(tr[5])), rtol=1e-12, atol=0
    )
    nested = element_weights(
        t(bs).view(8, 10, 3), t(uav).view(8, 10, 2, 3), t(tr).view(8, 10, 3, 3)
    )
    torch.testing.assert_close(nested.reshape(80, 200, 3), batched, rtol=1e-12, atol=0)


@pytest.mark.parametrize("u", [1, 2])
def test_additive_weight_factors_multiply_out_to_the_weights(u):
    """x * head, rounded once and put in [..., U*N, M] order, is element_weights bit for bit;
    None where the product form is not what element_weights computes."""
    rng = np.random.default_rng(11)
    bs, uav, tr = random_geometries(rng, 90, u, 3)
    t = lambda x: as_t(x, torch.float32)  # noqa: E731
    p = ChannelParams(nx=4, ny=5)
    f = additive_weight_factors(t(bs), t(uav), t(tr), p)
    assert f is not None and f.rows == 90 * u
    kb, nx, ny, m, kc = f.x.shape
    w = (
        (f.x * f.head)
        .movedim(-1, 1)
        .reshape(kb * kc, nx * ny, m)[: f.rows]
        .reshape(90, u * nx * ny, m)
    )
    assert torch.equal(w, element_weights(t(bs), t(uav), t(tr), p))
    assert additive_weight_factors(t(bs[:10]), t(uav[:10]), t(tr[:10]), p) is None  # < 64 rows
    assert additive_weight_factors(t(bs), t(uav), t(tr), ChannelParams(far_field=True)) is None
    loud = ChannelParams(nx=4, ny=5, tx_power_dbm=80.0)  # large SNRs: log(1 + g) not linear
    assert additive_weight_factors(t(bs), t(uav), t(tr), loud) is None
    grad = t(uav).requires_grad_()
    assert additive_weight_factors(t(bs), grad, t(tr), p) is None


def test_element_numbering_uav_by_uav_and_row_major():
    # a train far along +x: elements with larger x offsets (larger i) are closer, hence stronger
    p = ChannelParams(nx=3, ny=2, dx_m=1.0, dy_m=1.0)
    bs = torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64)
    uavs = torch.tensor([[0.0, 0.0, 100.0], [0.0, 50.0, 100.0]], dtype=torch.float64)
    trains = torch.tensor([[400.0, 0.0, 0.0]], dtype=torch.float64)
    g = log_element_snr(bs, uavs, trains, p)[:, 0]
    want = np.log(ref_snr(bs.numpy(), uavs.numpy(), trains.numpy(), p)[:, 0])
    np.testing.assert_allclose(g.numpy(), want, rtol=1e-12)
    assert g.shape == (12,)
    first = g[:6].view(3, 2)  # UAV 0, [i, j]
    assert (first[1:] > first[:-1]).all()  # i grows along +x


def test_additive_large_snr_uses_exact_log1p():
    # high power and short range: g >> 1 somewhere, so log(1 + g) is not its series
    p = ChannelParams(tx_power_dbm=60.0, noise_power_dbm=-150.0)
    bs, uavs, trains = (550, 350, 0), [(550, 300, 60)], [(550, 290, 0), (-3000, 0, 0)]
    for dtype in DTYPES:
        g = ref_snr(rounded(bs, dtype), rounded(uavs, dtype), rounded(trains, dtype), p)
        assert g.max() > 10 and g.min() < 1e-3
        got = element_weights(as_t(bs, dtype), as_t(uavs, dtype), as_t(trains, dtype), p)
        np.testing.assert_allclose(got.double().numpy(), ref_rate(g), rtol=RTOL[dtype])


@pytest.mark.parametrize("power_dbm", [10.0, 40.0, 55.0])
def test_additive_paths_for_growing_snr(power_dbm):
    # g ~ 1e-7 (rate = x * R_centre), ~1e-4 (two-term series), ~3e-3 (more terms / softplus)
    p = ChannelParams(tx_power_dbm=power_dbm)
    rng = np.random.default_rng(11)
    bs, uav, tr = random_geometries(rng, 80, 1, 4)
    uav[..., 2] = rng.uniform(50, 80, uav.shape[:-1])
    for dtype in DTYPES:
        got = (
            element_weights(as_t(bs, dtype), as_t(uav, dtype), as_t(tr, dtype), p).double().numpy()
        )
        bs_r, uav_r, tr_r = rounded(bs, dtype), rounded(uav, dtype), rounded(tr, dtype)
        for k in (0, 41, 79):
            want = ref_rate(ref_snr(bs_r[k], uav_r[k], tr_r[k], p))
            np.testing.assert_allclose(got[k], want, rtol=RTOL[dtype], atol=0)


def test_float32_agrees_with_float64_at_scale():
    rng = np.random.default_rng(3)
    bs, uav, tr = random_geometries(rng, 300, 1, 4)
    w32 = element_weights(
        as_t(bs, torch.float32), as_t(uav, torch.float32), as_t(tr, torch.float32)
    )
    w64 = element_weights(*(as_t(x, torch.float32).double() for x in (bs, uav, tr)))
    rel = (w32.double() / w64 - 1).abs().max().item()
    assert rel < 2e-6, rel


@pytest.mark.parametrize("model", ["additive", "coherent"])
@pytest.mark.parametrize("far_field", [False, True])
def test_gradients_wrt_uav_positions_are_finite_and_correct(model, far_field):
    p = ChannelParams(far_field=far_field)
    bs = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)
    trains = torch.tensor(
        [[300.0, 0, 0], [800, -10, 0], [550, 175, 0], [550, 175, 100]], dtype=torch.float64
    )
    # normal UAV, one straight above a train, one straight above the BS, one in a train's plane
    uavs = torch.tensor(
        [[[550.0, 175, 100]], [[550.0, 175, 60]], [[550.0, 350, 80]], [[300.0, 0, 100]]],
        dtype=torch.float64,
    )
    uavs.requires_grad_(True)
    w = element_weights(bs, uavs, trains, p, model)
    scale = 1.0 if model == "additive" else 1e4
    (w.sum() * scale).backward()
    assert torch.isfinite(uavs.grad).all()
    assert (uavs.grad.abs().sum(-1) > 0).all()
    # the analytic gradient matches central differences (first scenario, smooth trains only)
    h = 1e-3
    x0 = uavs.detach()[0:1].clone()
    uavs.grad = None
    element_weights(bs, uavs[0:1], trains[:3], p, model).sum().mul(scale).backward()
    trains = trains[:3]
    for axis in range(3):
        e = torch.zeros_like(x0)
        e[..., axis] = h
        num = (
            element_weights(bs, x0 + e, trains, p, model).sum()
            - element_weights(bs, x0 - e, trains, p, model).sum()
        ) / (2 * h)
        np.testing.assert_allclose(uavs.grad[0, 0, axis].item() / scale, num.item(), rtol=1e-5)


def test_gradients_float32_batched_finite():
    rng = np.random.default_rng(5)
    bs, uav, tr = random_geometries(rng, 100, 2, 4)
    u = as_t(uav, torch.float32).requires_grad_(True)
    w = element_weights(as_t(bs, torch.float32), u, as_t(tr, torch.float32))
    w.sum().backward()
    assert torch.isfinite(u.grad).all() and u.grad.abs().sum() > 0


# ----------------------------------------------------------------------------------------
# edge cases: no NaN/inf
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["additive", "coherent"])
def test_uav_straight_above_train_and_bs(model, dtype):
    p = ChannelParams()
    bs, trains = (550, 350, 0), [(550, 175, 0), (550, 350, 0)]
    for uav in ([(550, 175, 100)], [(550, 350, 100)]):
        g = ref_snr(bs, uav, trains, p)
        got = element_weights(as_t(bs, dtype), as_t(uav, dtype), as_t(trains, dtype), p, model)
        assert torch.isfinite(got).all()
        want = ref_rate(g) if model == "additive" else np.sqrt(g)
        np.testing.assert_allclose(got.double().numpy(), want, rtol=RTOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["additive", "coherent"])
def test_points_on_or_above_the_irs_plane_get_zero(model, dtype):
    # trains at the UAV's altitude (F = 0), above it, and exactly at its centre (zero distance)
    bs = as_t((550, 350, 0), dtype)
    uav = as_t([(550, 175, 100)], dtype).requires_grad_(True)
    trains = as_t([(300, 0, 100), (300, 0, 150), (550, 175, 100), (550, 175, 0)], dtype)
    w = element_weights(bs, uav, trains, model=model)
    assert torch.isfinite(w).all()
    assert (w[:, :3] == 0).all()
    assert (w[:, 3] > 0).all()
    w.sum().backward()
    assert torch.isfinite(uav.grad).all()
    # and a BS above the UAV blocks every link
    w2 = element_weights(as_t((550, 350, 200), dtype), uav.detach(), trains, model=model)
    assert (w2 == 0).all()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("model", ["additive", "coherent"])
def test_zero_and_tiny_distances_are_finite(model, dtype):
    p = ChannelParams()
    uav = as_t([(0.0, 0.0, 100.0)], dtype).requires_grad_(True)
    # a train 0.1 mm under element 0, the BS exactly at element 0's height 1 mm below the centre
    off0 = ref_offsets(10, 10, 0.01, 0.01)[0]
    trains = as_t([(off0[0], off0[1], 100.0 - 1e-4), (5.0, 0.0, 0.0)], dtype)
    bs = as_t((0.0, 0.0, 100.0 - 1e-3), dtype)
    w = element_weights(bs, uav, trains, p, model)
    assert torch.isfinite(w).all() and (w >= 0).all()
    assert w[0, 0] > w[50, 0]  # the element right over the train dominates
    w.sum().backward()
    assert torch.isfinite(uav.grad).all()
    log_g = log_element_snr(bs, uav.detach(), trains, p)
    assert log_g.max() <= LOG_CEIL and torch.isfinite(log_g).all()
    # the coincident point: zero distance between the UAV centre and the BS
    bs0 = as_t((0.0, 0.0, 100.0), dtype)
    w0 = element_weights(bs0, uav.detach(), trains, p, model)
    assert torch.isfinite(w0).all()


@pytest.mark.parametrize("model", ["additive", "coherent"])
def test_float32_tiny_gains_do_not_underflow(model):
    # 40 km away at grazing angles: g ~ 1e-31; the naive float32 product p * rho0^2 * F_b * F_t
    # * d_b^-2.6 * d_t^-2.8 (in watts) underflows to 0, the log-domain computation does not
    bs, uavs, trains = (0, 0, 0), [(40000, 0, 50)], [(80000, 0, 0)]
    p = ChannelParams()
    g = ref_snr(
        rounded(bs, torch.float32), rounded(uavs, torch.float32), rounded(trains, torch.float32), p
    )
    assert 0 < g.max() < 1e-30
    # the trap this test guards against: the same product formed in watts in float32 is 0
    f32 = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    d_b, d_t, cos = (
        f32(math.hypot(40000, 50)),
        f32(math.hypot(40000, 50)),
        f32(50 / math.hypot(40000, 50)),
    )
    naive = f32(0.01) * f32(0.01) ** 2 * d_b**-2.6 * d_t**-2.8 * cos**3 * cos**3
    assert naive.item() == 0.0
    got = element_weights(
        as_t(bs, torch.float32), as_t(uavs, torch.float32), as_t(trains, torch.float32), p, model
    )
    want = ref_rate(g) if model == "additive" else np.sqrt(g)
    assert (got > 0).all()
    np.testing.assert_allclose(got.double().numpy(), want, rtol=1e-5)


def test_input_validation():
    bs, uav, tr = torch.zeros(3), torch.zeros(1, 3), torch.zeros(4, 3)
    with pytest.raises(ValueError, match="model"):
        element_weights(bs, uav, tr, model="fancy")
    with pytest.raises(ValueError, match="uavs"):
        element_weights(bs, torch.zeros(3), tr)
    with pytest.raises(TypeError, match="dtype"):
        element_weights(bs, uav.double(), tr)
    with pytest.raises(TypeError, match="ChannelParams"):
        element_weights(bs, uav, tr, params={"nx": 3})


# ----------------------------------------------------------------------------------------
# Tang et al. (IEEE TWC 2021) path loss
# ----------------------------------------------------------------------------------------
TANG_LAMBDA = SPEED_OF_LIGHT_MPS / 10.5e9


def tang_params(**kw) -> ChannelParams:
    base = dict(
        pathloss="tang",
        nx=8,
        ny=32,
        dx_m=0.01,
        dy_m=0.01,
        wavelength_m=TANG_LAMBDA,
        alpha=0.7,
        gain_tx_dbi=21.0,
        gain_rx_dbi=21.0,
        tx_power_dbm=0.0,
        noise_power_dbm=0.0,
    )
    base.update(kw)
    return ChannelParams(**base)


def tang_closed_form_db(d1, d2, theta_t, theta_r, p: ChannelParams) -> float:
    """PL = 64 pi^3 d1^2 d2^2 / (Gt Gr G M^2 N^2 dx dy lambda^2 F(t) F(r) A^2), far field, in dB."""
    g = numeric_pattern_gain(3)
    gt, gr = 10 ** (p.gain_tx_dbi / 10), 10 ** (p.gain_rx_dbi / 10)
    f_t, f_r = math.cos(theta_t) ** 3, math.cos(theta_r) ** 3
    n_cells = p.nx * p.ny
    pl = (
        64
        * math.pi**3
        * d1**2
        * d2**2
        / (gt * gr * g * n_cells**2 * p.dx_m * p.dy_m * p.wavelength_m**2 * f_t * f_r * p.alpha**2)
    )
    return 10 * math.log10(pl)


def coherent_path_loss_db(d1, d2, theta_t, theta_r, p: ChannelParams, phi_r=math.pi) -> float:
    """1 / ((sum_n a_n)^2 sigma^2 / Pt) in dB for Tx and Rx at the given distances and angles."""
    c = np.array([0.0, 0.0, 100.0])
    tx = c + d1 * np.array([math.sin(theta_t), 0.0, -math.cos(theta_t)])
    rx = c + d2 * np.array(
        [
            math.sin(theta_r) * math.cos(phi_r),
            math.sin(theta_r) * math.sin(phi_r),
            -math.cos(theta_r),
        ]
    )
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    a = element_weights(t(tx), t(c[None]), t(rx[None]), p, "coherent")[:, 0]
    snr = a.sum().item() ** 2
    return -10 * math.log10(snr / p.snr_scale)


def test_numeric_pattern_gain_of_cos3_is_8():
    assert numeric_pattern_gain(3) == pytest.approx(8.0, rel=1e-10)
    for q in (0, 1, 3, 5.5):
        assert pattern_gain(q) == pytest.approx(numeric_pattern_gain(q), rel=1e-10)


@pytest.mark.parametrize(
    "d1,d2,theta_t,theta_r", [(20, 30, 0.0, 0.3), (50, 60, 0.5, 0.2), (100, 40, 0.9, 0.6)]
)
def test_tang_matches_far_field_closed_form(d1, d2, theta_t, theta_r):
    p = tang_params()
    got = coherent_path_loss_db(d1, d2, theta_t, theta_r, p)
    want = tang_closed_form_db(d1, d2, theta_t, theta_r, p)
    assert abs(got - want) < 0.1, (got, want)
    # and the per-cell terms agree with the independent per-cell reference
    c = np.array([0.0, 0.0, 100.0])
    tx = c + d1 * np.array([math.sin(theta_t), 0.0, -math.cos(theta_t)])
    rx = c + d2 * np.array([-math.sin(theta_r), 0.0, -math.cos(theta_r)])
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    a = element_weights(t(tx), t(c[None]), t(rx[None]), p, "coherent")
    np.testing.assert_allclose(a.numpy() ** 2, ref_snr(tx, c[None], rx[None], p), rtol=1e-10)


def test_tang_scaling_laws():
    p = tang_params()
    base = coherent_path_loss_db(40, 60, 0.4, 0.5, p)
    doubled = coherent_path_loss_db(80, 120, 0.4, 0.5, p)
    assert doubled - base == pytest.approx(20 * math.log10(4), abs=0.01)  # 12.04 dB
    more = coherent_path_loss_db(40, 60, 0.4, 0.5, tang_params(nx=16))
    assert base - more == pytest.approx(20 * math.log10(2), abs=0.01)  # 6.02 dB


def test_tang_uses_free_space_exponents_and_ignores_rho0():
    p = tang_params(rho0_db=-50.0, delta_bu=4.0, delta_ut=4.0)
    assert coherent_path_loss_db(40, 60, 0.4, 0.5, p) == pytest.approx(
        coherent_path_loss_db(40, 60, 0.4, 0.5, tang_params()), abs=1e-9
    )


# ----------------------------------------------------------------------------------------
# far-field fast path and its bound
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("nx,dx", [(10, 0.01), (100, 0.01), (32, 0.043)])
def test_far_field_deviation_is_within_its_bound_and_the_bound_is_tight(nx, dx):
    rng = np.random.default_rng(nx)
    bs, uav, tr = random_geometries(rng, 200, 1, 4)
    exact = ChannelParams(nx=nx, ny=nx, dx_m=dx, dy_m=dx)
    far = ChannelParams(nx=nx, ny=nx, dx_m=dx, dy_m=dx, far_field=True)
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    le = log_element_snr(t(bs), t(uav), t(tr), exact)
    lf = log_element_snr(t(bs), t(uav), t(tr), far)
    dev = (le - lf).abs().amax(-2)  # [B, M] worst element per UAV and train
    bound = far_field_log_error_bound(t(bs), t(uav), t(tr), exact)[:, 0]  # [B, M]
    assert (dev <= bound * (1 + 1e-9)).all()
    ratio = (dev / bound).numpy()
    assert np.median(ratio) > 0.5 and ratio.max() > 0.9  # reasonably tight
    # the bound's closed form: (q + d_bu) log(d_b / (d_b - r)) + (q + d_ut) log(d_t / (d_t - r))
    r = math.hypot((nx - 1) * dx / 2, (nx - 1) * dx / 2)
    d_b = np.linalg.norm(uav[:, 0] - bs, axis=-1)
    d_t = np.linalg.norm(uav[:, :1] - tr, axis=-1)
    closed = 5.6 * np.log(d_b / (d_b - r))[:, None] + 5.8 * np.log(d_t / (d_t - r))
    np.testing.assert_allclose(bound.numpy(), closed, rtol=1e-9)


def test_far_field_paper_case_values():
    # the numbers quoted in docs/model.md: UAV 100 m from the BS and 300 m from a train
    p = ChannelParams()
    r = p.array_radius_m
    assert r == pytest.approx(0.045 * math.sqrt(2))
    bound = 5.6 * math.log(100 / (100 - r)) + 5.8 * math.log(300 / (300 - r))
    assert bound == pytest.approx(4.80e-3, rel=1e-3)  # |log g error| <= 0.0048: 0.48 %, 0.021 dB
    bs = torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64)
    uav = torch.tensor([[60.0, 0.0, 80.0]], dtype=torch.float64)  # 100 m from the BS
    train = torch.tensor(
        [[60.0 + math.sqrt(300**2 - 80**2), 0.0, 0.0]], dtype=torch.float64
    )  # 300 m
    got = far_field_log_error_bound(bs, uav, train, p)
    assert got.item() == pytest.approx(bound, rel=1e-9)
    w = element_weights(bs, uav, train, p)
    wf = element_weights(bs, uav, train, ChannelParams(far_field=True))
    assert ((wf / w - 1).abs().max().item()) <= math.expm1(bound)


def test_far_field_weights_are_the_centre_value():
    p = ChannelParams(far_field=True, nx=4, ny=3)
    bs, uavs, trains = GEOMETRIES[4]
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    w = element_weights(t(bs), t(uavs), t(trains), p)
    assert w.shape == (24, 4)
    centre = ref_rate(ref_snr(bs, uavs, trains, ChannelParams(nx=1, ny=1)))  # [U, M]
    np.testing.assert_allclose(
        w.view(2, 12, 4).numpy(), np.repeat(centre[:, None], 12, 1), rtol=1e-12
    )


# ----------------------------------------------------------------------------------------
# train rates for an assignment
# ----------------------------------------------------------------------------------------
def ref_los_phase(bs, uavs, trains, p):
    off = ref_offsets(p.nx, p.ny, p.dx_m, p.dy_m)
    out = np.zeros((len(uavs) * len(off), len(trains)))
    for u, c in enumerate(np.asarray(uavs, float)):
        for k, o in enumerate(off):
            pos = c + o
            for m, t in enumerate(np.asarray(trains, float)):
                out[u * len(off) + k, m] = (
                    -2
                    * math.pi
                    * (np.linalg.norm(pos - bs) + np.linalg.norm(pos - t))
                    / p.wavelength_m
                )
    return out


def test_train_rates_both_models_against_reference():
    bs, uavs, trains = GEOMETRIES[1]
    p = ChannelParams()
    g = ref_snr(bs, uavs, trains, p)
    rng = np.random.default_rng(0)
    assign = rng.integers(0, 4, 100)
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    idx = torch.as_tensor(assign)
    add = train_rates(t(bs), t(uavs), t(trains), idx, p, "additive").numpy()
    coh = train_rates(t(bs), t(uavs), t(trains), idx, p, "coherent").numpy()
    for m in range(4):
        sel = assign == m
        assert add[m] == pytest.approx(ref_rate(g[sel, m]).sum(), rel=1e-12)
        assert coh[m] == pytest.approx(ref_rate(np.sqrt(g[sel, m]).sum() ** 2), rel=1e-12)
    # coherent combining beats the paper's additive sum by roughly the number of elements
    assert (coh > 10 * add).all()
    # rates_from_weights / served_weight agree with train_rates
    w = element_weights(t(bs), t(uavs), t(trains), p, "coherent")
    np.testing.assert_allclose(rates_from_weights(w, idx, p, "coherent").numpy(), coh, rtol=1e-12)
    np.testing.assert_allclose(
        served_weight(w, idx).numpy(),
        [np.sqrt(g[assign == m, m]).sum() for m in range(4)],
        rtol=1e-12,
    )


@pytest.mark.parametrize("bits", [1, 2, 3])
def test_quantised_phases_against_reference_complex_sum(bits):
    bs, uavs, trains = GEOMETRIES[1]
    p = ChannelParams(nx=6, ny=6)
    g = ref_snr(bs, uavs, trains, p)
    psi = ref_los_phase(np.asarray(bs, float), uavs, trains, p)
    assign = np.arange(36) % 4
    step = 2 * math.pi / 2**bits
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    got = train_rates(
        t(bs), t(uavs), t(trains), torch.as_tensor(assign), p, "coherent", phase_bits=bits
    ).numpy()
    for m in range(4):
        sel = np.flatnonzero(assign == m)
        theta = np.round(np.mod(-psi[sel, m], 2 * math.pi) / step) * step  # co-phase, then quantise
        s = np.sum(np.sqrt(g[sel, m]) * np.exp(1j * (psi[sel, m] + theta)))
        assert got[m] == pytest.approx(ref_rate(abs(s) ** 2), rel=1e-9)


def test_quantisation_loss_matches_theory_on_a_large_array():
    # residual phase errors ~ uniform on [-pi/L, pi/L]: SNR loss ~ sinc^2(pi / L), L = 2^bits
    p = ChannelParams(nx=40, ny=40, dx_m=0.01, dy_m=0.01, wavelength_m=0.0123)
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    bs, uav, tr = t([550.0, 350.0, 0.0]), t([[500.0, 175.0, 120.0]]), t([[300.0, 0.0, 0.0]])
    assign = torch.zeros(1600, dtype=torch.long)
    w = element_weights(bs, uav, tr, p, "coherent")
    full = served_weight(w, assign)[0].item() ** 2
    for bits in (1, 2):
        r = train_rates(bs, uav, tr, assign, p, "coherent", phase_bits=bits)[0].item()
        snr = 2 ** (r / p.bandwidth_hz) - 1
        lvl = 2**bits
        theory = (math.sin(math.pi / lvl) / (math.pi / lvl)) ** 2
        assert snr / full == pytest.approx(theory, rel=0.05)


def test_phases_and_quantiser():
    bs, uavs, trains = GEOMETRIES[0]
    p = ChannelParams(nx=3, ny=3)
    t = lambda x: as_t(x, torch.float64)  # noqa: E731
    psi = los_phase(t(bs), t(uavs), t(trains), p).numpy()
    want = np.angle(np.exp(1j * ref_los_phase(np.asarray(bs, float), uavs, trains, p)))
    np.testing.assert_allclose(np.exp(1j * psi), np.exp(1j * want), atol=1e-9)
    assign = torch.tensor([0, 1, 2, 3, 0, 1, 2, 3, 0])
    th = element_phases(t(bs), t(uavs), t(trains), assign, p)
    res = np.exp(1j * (psi[np.arange(9), assign.numpy()] + th.numpy()))
    np.testing.assert_allclose(res, 1.0, atol=1e-9)  # continuous phases co-phase exactly
    q = quantize_phase(torch.tensor([0.1, 1.0, 3.0, 6.2]), 2)
    np.testing.assert_allclose(q.numpy(), [0.0, math.pi / 2, math.pi, 2 * math.pi], atol=1e-6)
    with pytest.raises(ValueError, match="phase_bits"):
        quantize_phase(torch.zeros(2), 0)


def test_served_weight_shape_check():
    with pytest.raises(ValueError, match="train_of"):
        served_weight(torch.ones(2, 5, 3), torch.zeros(2, 4, dtype=torch.long))


# ----------------------------------------------------------------------------------------
# the worked example of docs/model.md
# ----------------------------------------------------------------------------------------
def test_worked_example_numbers():
    """docs/model.md's worked example: BS (550, 350, 0), UAV at the SU position (550, 175, 100),
    trains at x = 300, 800, 700, 400 on the tracks y = 0, -10, 0, -10 (slot 15 of the paper
    scenario, to the 0.3 m grid of its schedule). The numbers are those printed in the docs."""
    from marl_irs.config import EnvConfig
    from marl_irs.scenario import paper_scenario

    cfg = EnvConfig()
    sc = paper_scenario(cfg, dtype=torch.float64)
    at15, _ = sc.trains.advanced(15 * cfg.dt_s).positions()
    tr = np.array([[300, 0, 0], [800, -10, 0], [700, 0, 0], [400, -10, 0]], dtype=float)
    np.testing.assert_allclose(sc.uav_start_m[0].numpy(), [[550, 175, 100]])
    np.testing.assert_allclose(at15[0].numpy(), tr, atol=0.5)
    bs, uav = np.array([550.0, 350.0, 0.0]), np.array([[550.0, 175.0, 100.0]])
    p = ChannelParams()
    # centre quantities, by hand
    d_b = math.hypot(175, 100)
    d_t = np.linalg.norm(uav[0] - tr, axis=1)
    assert d_b == pytest.approx(201.556, abs=1e-3)
    np.testing.assert_allclose(d_t, [321.131, 326.688, 251.247, 258.312], atol=1e-3)
    np.testing.assert_allclose(
        np.degrees(np.arccos(100 / d_t)), [71.856, 72.175, 66.546, 67.224], atol=1e-3
    )
    g_c = ref_snr(bs, uav, tr, ChannelParams(nx=1, ny=1))[0]
    np.testing.assert_allclose(g_c, [3.60266e-9, 3.26142e-9, 1.49553e-8, 1.27333e-8], rtol=1e-5)
    # per-element rates and train rates from the code
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    r = element_weights(t(bs), t(uav), t(tr), p).numpy()
    np.testing.assert_allclose(r, ref_rate(ref_snr(bs, uav, tr, p)), rtol=1e-10)
    np.testing.assert_allclose(r.mean(0), [0.10395, 0.094105, 0.43152, 0.36741], rtol=1e-4)
    np.testing.assert_allclose(r.min(0), [0.10382, 0.093988, 0.43109, 0.36706], rtol=1e-4)
    np.testing.assert_allclose(r.max(0), [0.10408, 0.094222, 0.43194, 0.36775], rtol=1e-4)
    assign = torch.arange(100) % 4  # equal split, element n serves train n % 4
    add = train_rates(t(bs), t(uav), t(tr), assign, p).numpy()
    coh = train_rates(t(bs), t(uav), t(tr), assign, p, "coherent").numpy()
    coh2 = train_rates(t(bs), t(uav), t(tr), assign, p, "coherent", phase_bits=2).numpy()
    np.testing.assert_allclose(add, [2.5986, 2.3528, 10.788, 9.1854], rtol=1e-4)
    np.testing.assert_allclose(coh, [64.965, 58.819, 269.69, 229.63], rtol=1e-4)
    np.testing.assert_allclose(coh2, [52.391, 49.032, 217.01, 188.23], rtol=1e-4)
    # the additive max-min optimum with all-equal element rates: Z = N / sum_m 1 / R_m
    assert 100 / np.sum(1 / r.mean(0)) == pytest.approx(3.954, abs=1e-3)
