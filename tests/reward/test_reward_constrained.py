"""Constrained reward templates, reflection rounds and bad model output (transformers backend).

The models here are tiny random Llamas built in the test's folder (no downloads): what the
constraint guarantees must hold whatever the weights say.
"""

from __future__ import annotations

import pytest

from env.features import feature_groups, feature_names
from stages.base import StageError, load_backend
from stages.reward import BACKENDS, llm_backend
from stages.reward.config import TransformersRewardConfig
from stages.reward.derive import number
from stages.reward.expression import compile_expression
from stages.reward.llm_model import Generation, SamplingSettings, TextGenerator
from stages.reward.reward_template import TemplateGrammar, parse_template, template_expression
from stages.types import NodeReward, RewardCandidate

from .fakes import make_context
from .test_reward_llm import build_tiny_model

NAMES = feature_names()
GROUPS = feature_groups()


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny_llama")
    build_tiny_model(folder)
    return folder


# -- the template language --------------------------------------------------------------------


def test_grammar_accepts_filled_templates_and_refuses_anything_else():
    grammar = TemplateGrammar(NAMES, max_terms=2)
    good = "increase base_x weight 2\nreach q_boom to -0.35 within 0.05 weight 1.5\nend\n"
    state = grammar.run(good)
    assert state is not None and state.final
    parsed = parse_template(good, grammar)
    assert parsed.complete and [t.verb for t in parsed.terms] == ["increase", "reach"]
    text = template_expression(parsed.terms)
    assert text == (
        "2*(base_x - prev_base_x) + 1.5*(max(abs(prev_q_boom + 0.35) - 0.05, 0) - "
        "max(abs(q_boom + 0.35) - 0.05, 0))"
    )
    assert compile_expression(text, NAMES, GROUPS).features_used == ["base_x", "q_boom"]
    for bad in (
        "increase speed_of_robot weight 2\n",  # not a feature
        "increase base_x weight -2\n",  # weights are unsigned
        "increase base_x weight 123\n",  # at most two digits before the point
        "__import__('os')",
        "end\n",  # at least one term
        "increase base_x weight 1\nincrease base_x weight 1\nincrease base_x weight 1\n",
    ):
        assert grammar.run(bad) is None, bad
    assert grammar.run("increase base_x weight 1\nend\nmore") is None  # nothing after end


def test_penalize_and_decrease_terms_have_their_signs():
    grammar = TemplateGrammar(NAMES, max_terms=3)
    parsed = parse_template("penalize base_wy weight 0.1\ndecrease q_boom weight 3\nend\n", grammar)
    assert template_expression(parsed.terms) == "-0.1*abs(base_wy) + 3*(prev_q_boom - q_boom)"


# -- constrained generation from a random model ----------------------------------------------


def test_random_model_under_the_mask_always_writes_compiling_templates(tiny_model):
    generator = TextGenerator(tiny_model, threads=1)
    grammar = TemplateGrammar(NAMES, max_terms=3)
    settings = SamplingSettings(max_new_tokens=400, temperature=1.0, top_p=1.0)
    answers = [
        a
        for seed in range(3)
        for a in generator.fill_template("reward terms:\n", 4, seed, settings, grammar)
    ]
    assert len(answers) == 12
    for answer in answers:
        parsed = parse_template(answer.text, grammar)
        assert not answer.cut and parsed.complete and parsed.terms, answer.text
        compile_expression(template_expression(parsed.terms), NAMES, GROUPS)
    # ...and without the mask the same model writes no template at all
    free = generator.sample("reward terms:\n", 4, 0, SamplingSettings(60, 1.0, 1.0))
    assert not any(parse_template(a.text, grammar).complete for a in free)


def test_prompt_cache_changes_no_answer(tiny_model, monkeypatch):
    generator = TextGenerator(tiny_model, threads=1)
    grammar = TemplateGrammar(NAMES, max_terms=3)
    settings = SamplingSettings(max_new_tokens=400, temperature=1.0, top_p=1.0)
    prompt = "reward terms for the drive: " * 20
    cached = generator.fill_template(prompt, 3, 7, settings, grammar)
    monkeypatch.setattr(generator, "_prompt_cache", lambda ids, k: None)
    assert generator.fill_template(prompt, 3, 7, settings, grammar) == cached


def test_token_limit_cuts_the_answer_and_the_candidate_fails(tmp_path, fake_env, tiny_model):
    config = TransformersRewardConfig(
        model=str(tiny_model), rounds=2, candidates=2, max_new_tokens=8, threads=1
    )
    out = load_backend(BACKENDS, "transformers")(config).run(
        make_context(tmp_path, config, n_demos=1)
    )
    rewards = list(out.node_payloads["demo_000"].values())
    candidates = [c for r in rewards for c in r.candidates]
    assert len(candidates) == 3 * 2 * 2  # 3 leaves x 2 rounds x 2 candidates
    assert all(c.cut and not c.compiled and not c.passed for c in candidates)
    assert all(
        "cut at the token limit (8 new tokens)" in (c.extraction_error or "") for c in candidates
    )
    assert all(r.fallback and r.rounds == 2 for r in rewards)
    assert out.metrics["llm_candidates_cut"] == 12 and out.metrics["llm_validated"] == 0


class EndlessModel:
    """A model that never stops (or, with ``nothing``, stops at once): ``generate`` returns
    ``max_new_tokens`` tokens of no end-of-text, ignoring any logits processor; the prompt
    itself runs through the real tiny model."""

    def __init__(self, model, nothing: bool = False) -> None:
        self.model = model
        self.config = model.config
        self.nothing = nothing

    def __call__(self, *args, **kwargs):
        return self.model(*args, **kwargs)

    def generate(self, batch, max_new_tokens, **kwargs):
        import torch

        new = torch.full((batch.shape[0], max_new_tokens), 40)  # one letter, forever
        if self.nothing:
            new[:, 0] = kwargs["eos_token_id"]
        return torch.cat([batch, new], dim=1)


@pytest.mark.parametrize("mode", ["constrained", "free"])
@pytest.mark.parametrize("nothing", [False, True])
def test_endless_or_empty_answers_are_failed_candidates(tiny_model, mode, nothing):
    generator = TextGenerator(tiny_model, threads=1)
    generator.model = EndlessModel(generator.model, nothing)
    config = TransformersRewardConfig(model=str(tiny_model), mode=mode, candidates=2)
    settings = SamplingSettings(config.max_new_tokens, 1.0, 1.0)
    grammar = TemplateGrammar(NAMES, 3)
    if mode == "constrained":
        answers = generator.fill_template("p", 2, 0, settings, grammar)
    else:
        answers = generator.sample("p", 2, 0, settings)
    assert [a.cut for a in answers] == [not nothing] * 2
    assert all(a.tokens == (0 if nothing else config.max_new_tokens) for a in answers)
    from stages.reward.llm_rounds import LeafRewardWriter
    from stages.types import RewardSource

    writer = LeafRewardWriter(
        config, generator, "", NAMES, GROUPS, 0.2, 0, RewardSource(backend="transformers")
    )
    for answer in answers:
        candidate = writer.candidate(answer, 0)
        assert candidate.expression is None or candidate.cut
        assert candidate.extraction_error


def test_missing_model_is_one_line_without_traceback(tmp_path, fake_env):
    config = TransformersRewardConfig(model=str(tmp_path / "no_such_model"))
    backend = load_backend(BACKENDS, "transformers")(config)
    with pytest.raises(StageError) as caught:
        backend.run(make_context(tmp_path, config, n_demos=1))
    assert "no_such_model does not exist" in str(caught.value)
    assert "\n" not in str(caught.value) and caught.value.__cause__ is None


# -- reflection rounds ------------------------------------------------------------------------


class ReflectingGenerator:
    """Answers a wrong template first; the right one only once feedback is in the prompt."""

    prompts: list[str] = []

    def __init__(self, folder, gguf_file=None, threads=None, device="cpu") -> None:
        pass

    def fill_template(self, prompt, k, seed, settings, grammar):
        type(self).prompts.append(prompt)
        if "phase 1" in prompt.split("The task to teach:")[1][:40] and "Attempt 1" in prompt:
            text = "increase base_x weight 1\nend\n"
        else:
            text = "decrease base_x weight 1\npenalize base_wy weight 0.5\nend\n"
        assert grammar.run(text).final
        return [Generation(text, tokens=12, cut=False) for _ in range(k)]


@pytest.fixture()
def reflecting(monkeypatch, tmp_path):
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    (model_dir / "config.json").write_text("{}")
    ReflectingGenerator.prompts = []
    monkeypatch.setattr(llm_backend, "TextGenerator", ReflectingGenerator)
    return str(model_dir)


def run_reflecting(tmp_path, model: str, rounds: int):
    config = TransformersRewardConfig(model=model, rounds=rounds, candidates=2)
    ctx = make_context(tmp_path, config, n_demos=2)
    out = load_backend(BACKENDS, "transformers")(config).run(ctx)
    return out, ReflectingGenerator.prompts


def test_feedback_of_a_round_reaches_the_next_prompt(tmp_path, fake_env, reflecting):
    out, prompts = run_reflecting(tmp_path, reflecting, rounds=3)
    drive = out.node_payloads["demo_000"]["1.1"]
    assert isinstance(drive, NodeReward)
    assert drive.fallback is False and drive.rounds == 2
    assert drive.expression == "1*(base_x - prev_base_x)"
    assert [c.round for c in drive.candidates] == [0, 0, 1, 1]
    assert drive.chosen == 2 and drive.candidates[2].passed
    first = drive.candidates[0]
    assert first.validation is not None and not first.passed
    assert [t.expression for t in first.terms] == [
        "1 * (prev_base_x - base_x)",
        "-(0.5 * abs(base_wy))",
    ]
    # the second prompt of the leaf carries round 1's failure and per-term returns
    leaf_prompts = [p for p in prompts if "The task to teach: phase 1." in p]
    assert len(leaf_prompts) == 2 and "Earlier rewards" not in leaf_prompts[0]
    feedback = leaf_prompts[1]
    assert "Earlier rewards for this task (round 1)" in feedback
    assert "decrease base_x weight 1" in feedback and "penalize base_wy weight 0.5" in feedback
    assert first.validation.reason is not None and first.validation.reason in feedback
    term = first.terms[0]
    assert f"demonstration {term.demo:.3g}, holding still {term.hold:.3g}" in feedback
    # leaves that never pass run every round and fall back; other demos are out of scope
    boom = out.node_payloads["demo_000"]["1.2"]
    assert boom.fallback and boom.rounds == 3 and len(boom.candidates) == 6
    other = out.node_payloads["demo_001"]["1.1"]
    assert other.source.backend == "demo" and not other.candidates and not other.fallback
    m = out.metrics
    assert (m["llm_leaves"], m["llm_validated"], m["llm_candidates"]) == (3, 1, 4 + 6 + 6)
    assert m["llm_candidates_compiled_fraction"] == 1.0 and m["llm_rounds_needed_median"] == 2


def test_prompts_never_carry_the_demo_backends_derivation(tmp_path, fake_env, reflecting):
    out, prompts = run_reflecting(tmp_path, reflecting, rounds=2)
    assert len(prompts) >= 5
    for reward in out.node_payloads["demo_000"].values():
        derived = reward.derived
        secrets = [derived.expression, derived.termination]
        secrets += [number(t) for t in derived.targets.values()]
        secrets += [part.strip() for part in derived.termination.split(" and ")]
        for prompt in prompts:
            for secret in secrets:
                assert secret not in prompt, secret
    # ...while the statistics of the segment are there
    assert "- base_x increased from 0 to 1.99 (min 0, max 1.99)" in prompts[0]


# -- config and stored payloads -------------------------------------------------------------


def test_config_defaults_and_bounds():
    config = TransformersRewardConfig()
    assert (config.mode, config.rounds, config.scope) == ("constrained", 3, "reference")
    assert config.prompt == "prompts/reward_template.txt"
    assert TransformersRewardConfig(mode="free").prompt == "prompts/reward.txt"
    with pytest.raises(ValueError, match="rounds"):
        TransformersRewardConfig(rounds=0)
    with pytest.raises(ValueError, match="extra"):
        TransformersRewardConfig(round=2)


def test_candidates_stored_before_reflection_still_load():
    old = {"answer": "reward = 1", "expression": "1", "compiled": True, "passed": False}
    candidate = RewardCandidate.model_validate(old)
    assert candidate.round == 0 and candidate.cut is False and candidate.terms == []
