"""A model directory read as data: nothing in it runs code, and nothing loads before its manifest
is checked.

A trained model's directory (``train``, ``imitate``) holds:

* ``run.json``, the manifest (``check_manifest``): what the run was (algorithm, task, env id, env
  kwargs with the observation layout, probe, frame stack) and, under ``files``, the file of each
  role ("model", "vecnormalize") with its sha256. Its keys, types and ranges are checked, and so
  is every file's digest, before anything else is read (``read_manifest``, ``read_named``); a
  normalisation file beside the model that the manifest does not name is refused, and so is one
  that it names but that is missing or differs.
* ``model.zip``, SB3's archive, read by ``load_model`` without unpickling anything: SB3 keeps some
  fields of the archive's ``data`` JSON as cloudpickled objects (``:serialized:``); each one of
  ``REBUILT`` is built instead from what the run records (the env's spaces, the algorithm's
  policy class, the readable copy of ``policy_kwargs`` SB3 writes beside the pickle), any other
  pickled field is refused, and the weights (``*.pth``) are read by SB3 with ``torch.load(...,
  weights_only=True)``. The model acts as SB3's own ``load`` of the file, bit for bit.
* ``vecnormalize.json``, the ``VecNormalize`` statistics and settings (``save_vecnormalize``,
  ``load_vecnormalize``): plain numbers (a float64 comes back from JSON exactly).

A pickle (SB3's ``VecNormalize.save``, the format of earlier versions of this project's
directories) runs whatever code it names when it is read, so it is read only when the caller
says that it trusts the file (``trust_pickle=True``): a file you made yourself, never one from
someone else. ``convert_dir`` (``python -m slider_chain_agents.model_dir --trust-pickle DIR ...``)
rewrites such a directory of your own in the new format, checking that the statistics come back
bit for bit, and adds the digests to its run.json. Each refusal is a one-line ``ValueError``
naming the file and what was expected.
"""

from .archive import load_model, load_replay_buffer, save_replay_buffer  # noqa: F401
from .convert import convert_dir, main  # noqa: F401
from .files import (  # noqa: F401
    MAX_JSON_BYTES,
    NORM_FILE,
    PICKLE_FILE,
    TRUST,
    parse_json,
    read_bytes,
    sha256_file,  # noqa: F401
)
from .manifest import (  # noqa: F401
    check_manifest,
    manifest_candidates,
    norm_candidates,
    read_manifest,
    read_named,
    write_manifest,
)
from .normalization import (  # noqa: F401  # noqa: F401
    check_vecnormalize_state,
    load_vecnormalize,
    same_statistics,
    save_vecnormalize,
)
