"""The plumbing under the benchmark's programs, which knows nothing of driving: output-folder locks and
workers that die with their parent (`process`), local and Ray worker pools (`parallel`), file digests
(`files`), dataclass command lines (`cli`) and the config schemas every config is checked by (`schema`).

It is the lowest layer of `dos_envs` and imports nothing of the rest (tests/test_imports.py)."""
