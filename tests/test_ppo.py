"""CaT-PPO update pieces: the running normaliser against numpy, lr schedules, value clipping."""

import copy
import dataclasses

import numpy as np
import pytest
import torch

from catwarp.config import AccelConfig, PPOConfig
from catwarp.modules import (
  ALIGN,
  ActorCritic,
  RunningNorm,
  aligned_width,
  gaussian_entropy,
  gaussian_log_prob,
  mlp,
  mlp_aligned,
)
from catwarp.ppo import PPO, Rollout


def test_running_norm_matches_numpy_over_batches():
  rng = np.random.default_rng(0)
  batches = [rng.normal(loc=3.0, scale=2.0, size=(n, 4)) for n in (5, 17, 64)]
  norm = RunningNorm(4)
  for b in batches:
    norm.update(torch.tensor(b, dtype=torch.float32))
  allx = np.concatenate(batches)
  np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-5)
  np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-4)
  x = torch.tensor(allx[:3], dtype=torch.float32)
  np.testing.assert_allclose(norm(x).numpy(), (allx[:3] - allx.mean(0)) / np.sqrt(allx.var(0) + 1e-5), rtol=1e-4)


def rollout(T=4, N=8, obs=3, act=2, seed=0):
  g = torch.Generator().manual_seed(seed)
  r = Rollout.empty(T, N, obs, obs, act, "cpu")
  r.obs.copy_(torch.randn(T, N, obs, generator=g))
  r.critic_obs.copy_(r.obs)
  r.actions.copy_(torch.randn(T, N, act, generator=g))
  r.rewards.copy_(torch.rand(T, N, generator=g))
  r.delta.copy_(0.1 * torch.rand(T, N, generator=g))
  return r


def make(cfg, accel=None):
  torch.manual_seed(0)
  pol = ActorCritic(3, 3, 2, (8,), (8,), 1.0)
  return pol, PPO(pol, cfg, torch.device("cpu"), accel=accel)


def fill_old(pol, r):
  with torch.no_grad():
    logp, mu = pol.log_prob(r.obs, r.actions)
    r.log_probs.copy_(logp)
    r.mu.copy_(mu)
    r.values.copy_(pol.value(r.critic_obs))


def test_gaussian_log_prob_entropy_and_sampling_match_torch_distributions():
  torch.manual_seed(1)
  mu, log_std = torch.randn(5, 3), torch.randn(3)
  x = torch.randn(5, 3)
  ref = torch.distributions.Normal(mu, log_std.exp())
  torch.testing.assert_close(gaussian_log_prob(x, mu, log_std), ref.log_prob(x).sum(-1))
  torch.testing.assert_close(gaussian_entropy(log_std), ref.entropy().sum(-1)[0])
  pol = ActorCritic(4, 4, 3, (8,), (8,), init_std=0.5)
  obs = torch.randn(20000, 4)
  actions, logp, mu = pol.act(obs)
  with torch.no_grad():
    z = (actions - mu) / 0.5
    assert abs(float(z.mean())) < 0.02 and abs(float(z.std()) - 1.0) < 0.02  # a ~ N(mu, 0.5^2)
    torch.testing.assert_close(logp, pol.log_prob(obs, actions)[0])


@pytest.mark.parametrize("schedule", ["fixed", "linear", "adaptive"])
def test_update_improves_the_surrogate_and_follows_the_lr_schedule(schedule):
  cfg = PPOConfig(horizon=4, epochs=4, minibatch_size=8, lr=1e-3, lr_schedule=schedule, desired_kl=1e-9)
  pol, ppo = make(cfg)
  r = rollout()
  fill_old(pol, r)
  info = ppo.update(r, torch.zeros(8), progress=0.25)
  assert info["surrogate"] < 0.0  # the update moved the policy towards positive advantages
  assert np.isfinite(info["loss"]) and info["approx_kl"] >= 0.0 and 0.0 <= info["clipfrac"] <= 1.0
  if schedule == "fixed":
    assert info["lr"] == pytest.approx(1e-3)
  elif schedule == "linear":
    assert info["lr"] == pytest.approx(1e-3 * 0.75)
  else:  # the update's mean KL far above 2 x desired: lr / 1.5 for the next update (Eq. 7)
    assert info["lr"] == pytest.approx(1e-3 / 1.5)
    for _ in range(20):
      fill_old(pol, r)
      info = ppo.update(r, torch.zeros(8), progress=0.25)
    assert info["lr"] == pytest.approx(1e-5)  # the floor


def test_adaptive_lr_rises_when_the_kl_stays_small():
  cfg = PPOConfig(horizon=4, epochs=1, minibatch_size=32, lr=1e-4, lr_schedule="adaptive", desired_kl=1e3)
  pol, ppo = make(cfg)
  r = rollout()
  fill_old(pol, r)
  info = ppo.update(r, torch.zeros(8), progress=0.0)
  assert info["approx_kl"] < 0.5 * cfg.desired_kl
  assert info["lr"] == pytest.approx(1.5e-4)


def test_samples_of_non_finite_steps_are_left_out_of_the_update():
  """Two rollouts that differ only in what the samples marked nonfinite contribute themselves (their
  actions and behaviour log-probabilities; their rewards feed earlier steps' advantages, as any
  termination's do, and the env zeroes them) give the same update; without the mark, it changes."""
  cfg = PPOConfig(horizon=4, epochs=2, minibatch_size=8, lr=1e-2)
  mark = torch.zeros(4, 8)
  mark[1, 3] = mark[2, 5] = 1.0
  results = []
  for garbage, marked in ((0.0, True), (1e3, True), (1e3, False)):
    pol, ppo = make(cfg)
    r = rollout()
    fill_old(pol, r)
    r.actions[mark.bool()] += garbage
    r.log_probs[mark.bool()] -= garbage
    if marked:
      r.nonfinite.copy_(mark)
    torch.manual_seed(3)  # the same minibatch permutations
    info = ppo.update(r, torch.zeros(8), progress=0.0)
    results.append(({k: v.clone() for k, v in pol.state_dict().items()}, info))
  (a, ia), (b, ib), (c, _) = results
  for k in a:
    torch.testing.assert_close(a[k], b[k], msg=k)
  assert ia["value_loss"] == pytest.approx(ib["value_loss"]) and ia["approx_kl"] == pytest.approx(ib["approx_kl"])
  assert not torch.allclose(a["actor.0.weight"], c["actor.0.weight"])


def test_value_clipping_bounds_the_value_step():
  base = PPOConfig(horizon=4, epochs=1, minibatch_size=32, lr=1e-2, entropy_coef=0.0)
  losses = {}
  for clip in (None, 1e-6):
    pol, ppo = make(dataclasses.replace(base, value_clip=clip))
    r = rollout()
    fill_old(pol, r)
    r.values.add_(5.0)  # old values far from the returns: the clipped loss keeps the larger error
    losses[clip] = ppo.update(r, torch.zeros(8), progress=0.0)["value_loss"]
  assert losses[1e-6] > losses[None]


def reference_update(pol, cfg, r, last_values, perms):
  """The CaT-PPO update written plainly (torch.distributions, one sample tensor per quantity, stock
  Adam), to pin the fast one down: same GAE, advantage normalisation, clipped losses and steps."""
  from catwarp.gae import cat_gae

  rewards = r.rewards.clamp_min(cfg.reward_clip_min)
  adv, ret = cat_gae(
    rewards, r.values, last_values, r.terminal_values, r.delta, r.dones, r.timeouts, cfg.gamma, cfg.lam
  )
  obs, cobs, act = r.obs.flatten(0, 1), r.critic_obs.flatten(0, 1), r.actions.flatten(0, 1)
  old_logp, old_v, adv, ret = r.log_probs.flatten(), r.values.flatten(), adv.flatten(), ret.flatten()
  adv = (adv - adv.mean()) / (adv.std() + 1e-8)
  opt = torch.optim.Adam(pol.parameters(), lr=cfg.lr)
  mb = cfg.minibatch_size
  for e in range(cfg.epochs):
    for i in range(obs.shape[0] // mb):
      idx = perms[e, i * mb : (i + 1) * mb]
      dist = torch.distributions.Normal(pol.mu(obs[idx]), pol.log_std.exp())
      ratio = torch.exp(dist.log_prob(act[idx]).sum(-1) - old_logp[idx])
      surrogate = -torch.min(ratio * adv[idx], ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv[idx]).mean()
      v = pol.value(cobs[idx])
      v_loss = (v - ret[idx]).pow(2)
      v_clipped = old_v[idx] + (v - old_v[idx]).clamp(-cfg.value_clip, cfg.value_clip)
      v_loss = torch.max(v_loss, (v_clipped - ret[idx]).pow(2)).mean()
      loss = surrogate + 0.5 * cfg.value_coef * v_loss - cfg.entropy_coef * dist.entropy().sum(-1).mean()
      opt.zero_grad()
      loss.backward()
      torch.nn.utils.clip_grad_norm_(pol.parameters(), cfg.max_grad_norm)
      opt.step()


CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


@pytest.mark.parametrize(
  "device, fused, compile, align",
  [
    ("cpu", False, "off", True),
    ("cpu", False, "off", False),  # the network inputs as they come, not padded to ALIGN columns
    pytest.param("cuda", False, "off", True, marks=CUDA),
    pytest.param("cuda", True, "off", True, marks=CUDA),
    pytest.param("cuda", True, "on", True, marks=CUDA),  # compiled loss and compiled (foreach) Adam step
  ],
)
def test_update_matches_a_plain_reference(device, fused, compile, align):
  """On CUDA this also pins the capturable Adam (foreach, fused or compiled) with its device-tensor lr
  to stock Adam."""
  cfg = PPOConfig(
    horizon=4,
    epochs=3,
    minibatch_size=8,
    lr=1e-2,
    value_clip=0.2,
  )
  accel = AccelConfig(fused_adam=fused, compile=compile, align_inputs=align)
  r = rollout(seed=3)
  g = torch.Generator().manual_seed(4)
  r.dones.copy_((torch.rand(4, 8, generator=g) < 0.2).float())
  r.timeouts.copy_(r.dones * (torch.rand(4, 8, generator=g) < 0.5).float())
  r.terminal_values.copy_(torch.randn(4, 8, generator=g))
  last_values = torch.randn(8, generator=g)
  pol, _ = make(cfg)
  for norm in (pol.obs_norm, pol.critic_obs_norm):  # normalisers that are not the identity
    norm.update(r.obs.flatten(0, 1) * 2.0 + 1.0)
  fill_old(pol, r)
  r.values.add_(0.3 * torch.randn(4, 8, generator=g))  # old values off the current critic: clipping bites
  ref = ActorCritic(3, 3, 2, (8,), (8,), 1.0)
  ref.load_state_dict(pol.state_dict())
  start = {k: v.clone() for k, v in pol.state_dict().items()}
  pol.to(device)
  ppo = PPO(pol, cfg, torch.device(device), accel=accel)
  r_dev = Rollout(**{k: v.to(device) for k, v in dataclasses.asdict(r).items()})
  torch.manual_seed(7)
  ppo.update(r_dev, last_values.to(device), progress=0.0)
  torch.manual_seed(7)
  perms = torch.argsort(torch.rand((cfg.epochs, 32), device=device), dim=1).cpu()  # what update() drew
  reference_update(ref, cfg, r, last_values, perms)
  for (name, a), b in zip(pol.state_dict().items(), ref.state_dict().values()):
    torch.testing.assert_close(a.cpu(), b, rtol=1e-5, atol=1e-6, msg=name)
  assert not torch.equal(ref.state_dict()["actor.0.weight"], start["actor.0.weight"])


def test_aligned_mlp_pass_matches_the_plain_one():
  """mlp_aligned on inputs zero-padded to ALIGN columns (a view into a wider table, as the update
  takes them): the plain MLP's output and the same gradients, in the parameters' own shapes."""
  torch.manual_seed(0)
  net = mlp(5, (16, 8), 3)
  x = torch.randn(32, 5)
  assert aligned_width(5) == ALIGN == 8 and aligned_width(16) == 16
  table = torch.cat([x, torch.zeros(32, 3), torch.randn(32, 4)], 1)  # padded block, then other columns
  out = {}
  for name, y in (("plain", net(x)), ("aligned", mlp_aligned(net, table[:, :8]))):
    out[name] = (y, torch.autograd.grad(y.square().sum(), list(net.parameters())))
  torch.testing.assert_close(out["aligned"][0], out["plain"][0], rtol=1e-6, atol=1e-6)
  for a, b, p in zip(out["aligned"][1], out["plain"][1], net.parameters()):
    assert a.shape == p.shape
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_compiled_update_matches_the_eager_one():
  """--accel.compile on: the same two updates (parameters, diagnostics, adaptive lr) as without it.
  Every compiled graph can be kept in AOTAutograd's cache, so that a later process loads the loss's
  forward and backward instead of tracing and partitioning them again (a disabled torch.autocast in
  the graph made the cache refuse it)."""
  from torch._dynamo.utils import counters

  base = PPOConfig(horizon=4, epochs=2, minibatch_size=8, lr=1e-2, value_clip=0.2, lr_schedule="adaptive")
  runs = {}
  counters.clear()
  for compiled in (False, True):
    pol, ppo = make(base, AccelConfig(compile="on" if compiled else "off"))
    infos = []
    for it in range(2):
      r = rollout(seed=10 + it)
      fill_old(pol, r)
      torch.manual_seed(it)
      infos.append(ppo.update(r, torch.zeros(8), progress=0.0))
    runs[compiled] = (pol.state_dict(), infos)
  aot = counters["aot_autograd"]
  assert aot["autograd_cache_bypass"] == 0 and aot["autograd_cache_hit"] + aot["autograd_cache_miss"] >= 2, dict(aot)
  (eager, ie), (comp, ic) = runs[False], runs[True]
  for name in eager:
    torch.testing.assert_close(comp[name], eager[name], rtol=1e-5, atol=1e-6, msg=name)
  for a, b in zip(ie, ic):
    for k in a:
      assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-6), k


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=CUDA)])
def test_bf16_minibatch_loss_and_gradient_are_close_to_float32(device):
  """--accel.bf16 autocasts the network passes only: one minibatch's loss, diagnostics and gradient
  match float32's to bfloat16's precision, and are not float32 in disguise."""
  base = PPOConfig(value_clip=0.2)
  pol, _ = make(base)
  pol.to(device)
  ppo32 = PPO(pol, base, torch.device(device))
  ppo16 = PPO(pol, base, torch.device(device), accel=AccelConfig(bf16=True))
  g = torch.Generator().manual_seed(8)
  b = 256
  obs, act = torch.randn(b, 3, generator=g), torch.randn(b, 2, generator=g)
  with torch.no_grad():
    logp, mu = (x.cpu() for x in pol.log_prob(obs.to(device), act.to(device)))
    v = pol.value(obs.to(device)).cpu()
  logp_old, v_old = logp + 0.1 * torch.randn(b, generator=g), v + 0.2 * torch.randn(b, generator=g)
  rest = torch.stack([logp_old, v_old, torch.randn(b, generator=g), v + torch.randn(b, generator=g), torch.ones(b)], 1)
  rows = torch.cat([obs, obs, act, mu + 0.05 * torch.randn(b, 2, generator=g), rest], 1).to(device)
  out = {}
  for name, ppo in (("f32", ppo32), ("bf16", ppo16)):
    loss, stats = ppo._minibatch_loss(rows, (3, 3, 2, 2, 5), pol.log_std.detach().clone())
    grad = torch.cat([x.flatten() for x in torch.autograd.grad(loss, list(pol.parameters()))])
    out[name] = (stats, grad)
  (s32, g32), (s16, g16) = out["f32"], out["bf16"]
  assert not torch.equal(g32, g16), "bf16 changed nothing"
  assert torch.nn.functional.cosine_similarity(g32, g16, dim=0) > 0.999
  torch.testing.assert_close(s16[:4], s32[:4], rtol=2e-2, atol=2e-3)  # loss, surrogate, value loss, entropy


@pytest.mark.parametrize(
  "device, compile",
  [("cpu", "off"), pytest.param("cuda", "off", marks=CUDA), pytest.param("cuda", "on", marks=CUDA)],
)
def test_resumed_update_matches_the_continued_one(device, compile):
  """Adam's state through load_optimizer_state (as --run.resume does) gives the update that the
  optimiser would have made had it gone on: on CUDA also with the captured graph and the compiled step."""
  cfg = PPOConfig(horizon=4, epochs=2, minibatch_size=8, lr=1e-2, lr_schedule="adaptive")
  accel = AccelConfig(compile=compile)
  dev = torch.device(device)
  to = lambda r: Rollout(**{k: v.to(dev) for k, v in dataclasses.asdict(r).items()})  # noqa: E731
  pol, _ = make(cfg)
  pol.to(dev)
  ppo = PPO(pol, cfg, dev, accel=accel)
  r1, r2 = to(rollout(seed=20)), to(rollout(seed=21))
  fill_old(pol, r1)
  torch.manual_seed(1)
  ppo.update(r1, torch.zeros(8, device=dev), progress=0.0)
  saved_pol = {k: v.clone() for k, v in pol.state_dict().items()}
  saved_opt = copy.deepcopy(ppo.optimizer.state_dict())
  fill_old(pol, r2)
  runs = []
  for resumed in (False, True):
    if resumed:
      pol = ActorCritic(3, 3, 2, (8,), (8,), 1.0).to(dev)
      pol.load_state_dict(saved_pol)
      ppo = PPO(pol, cfg, dev, accel=accel)
      ppo.load_optimizer_state(copy.deepcopy(saved_opt))
    else:
      pol.load_state_dict(saved_pol)
    torch.manual_seed(2)
    info = ppo.update(r2, torch.zeros(8, device=dev), progress=0.0)
    runs.append(({k: v.detach().cpu().clone() for k, v in pol.state_dict().items()}, info))
  (a, ia), (b, ib) = runs
  for name in a:
    torch.testing.assert_close(b[name], a[name], rtol=1e-5, atol=1e-6, msg=name)
  assert ib["lr"] == pytest.approx(ia["lr"]) and ib["loss"] == pytest.approx(ia["loss"], rel=1e-5)
  assert not torch.equal(a["actor.0.weight"], saved_pol["actor.0.weight"].cpu())


@pytest.mark.parametrize(
  "device, compile",
  [("cpu", "off"), pytest.param("cuda", "off", marks=CUDA), pytest.param("cuda", "on", marks=CUDA)],
)
def test_critic_warmup_freezes_the_actor_in_every_update_path(device, compile):
  """--ppo.critic-warmup-iterations: frozen updates (eager, the captured graph from the second update
  on, compiled) leave the actor and log std bit for bit and hold the adaptive lr while the critic
  learns; unfrozen, the same captured graph moves the actor."""
  cfg = PPOConfig(horizon=4, epochs=2, minibatch_size=8, lr=1e-2, lr_schedule="adaptive", critic_warmup_iterations=3)
  dev = torch.device(device)
  to = lambda r: Rollout(**{k: v.to(dev) for k, v in dataclasses.asdict(r).items()})  # noqa: E731
  torch.manual_seed(0)
  pol = ActorCritic(3, 3, 2, (8,), (8,), 1.0).to(dev)
  ppo = PPO(pol, cfg, dev, accel=AccelConfig(compile=compile))
  r = to(rollout(seed=30))  # one rollout buffer, as the collector's: the graph is captured once for it
  start = {k: v.detach().clone() for k, v in pol.state_dict().items()}
  ppo.freeze_actor(True)
  for it in range(3):
    fill_old(pol, r)
    info = ppo.update(r, torch.zeros(8, device=dev), progress=0.0)
    assert info["lr"] == pytest.approx(cfg.lr), f"update {it + 1}: lr moved while frozen"
  assert ppo.captured == (device == "cuda")
  now = pol.state_dict()
  for name in ("actor.0.weight", "actor.0.bias", "actor.2.weight", "log_std"):
    assert torch.equal(now[name], start[name]), name
  assert not torch.equal(now["critic.0.weight"], start["critic.0.weight"]), "the critic did not learn"
  ppo.freeze_actor(False)  # the actor's Adam state restarts as a fresh optimiser's (bias correction and all)
  actor_params = [*pol.actor.parameters(), pol.log_std]
  for p in actor_params:
    assert all(float(t.abs().max()) == 0 for t in ppo.optimizer.state[p].values()), "actor's Adam state kept"
  assert float(ppo.optimizer.state[pol.critic[0].weight]["step"]) == 3 * 2 * 4  # updates x epochs x minibatches
  fill_old(pol, r)
  ppo.update(r, torch.zeros(8, device=dev), progress=0.0)
  assert not torch.equal(pol.state_dict()["actor.0.weight"], start["actor.0.weight"]), "the actor stayed frozen"
  assert float(ppo.optimizer.state[pol.log_std]["step"]) == 2 * 4  # counted from the release


def test_compile_parts_choose_what_torch_compiles():
  """--accel.compile-parts: with compile on, only the named parts of the update are compiled (the
  rollout's half-step is the collector's, Adam's step is compiled on CUDA only, so the CPU keeps the
  foreach kernels); none named compiles nothing; an unknown or repeated part is one line naming the
  option."""
  compiled = lambda f: hasattr(f, "_torchdynamo_orig_callable")  # noqa: E731  (torch.compile's wrapper)
  base = PPOConfig(horizon=4, epochs=1, minibatch_size=8)
  for parts, loss, gae in (
    (("loss", "gae", "adam", "rollout"), True, True),
    (("gae",), False, True),
    ((), False, False),
  ):
    accel = AccelConfig(compile="on", compile_parts=parts)
    accel.validate()
    _, ppo = make(base, accel)
    assert (compiled(ppo._loss), compiled(ppo._gae), compiled(ppo._adam_step)) == (loss, gae, False), parts
    assert accel.compiles("cpu") == bool(parts) and accel.compiles_part("rollout", "cpu") == ("rollout" in parts)
  assert not AccelConfig().compiles_part("loss", "cpu") and AccelConfig().compiles_part("adam", "cuda:0")
  assert not AccelConfig(compile_parts=("loss",)).compiles_part("adam", "cuda:0")
  for bad in (("loss", "loss"), ("loss", "everything")):
    with pytest.raises(ValueError, match="--accel.compile-parts must be distinct names among loss, gae, adam, rollout"):
      AccelConfig(compile_parts=bad).validate()
