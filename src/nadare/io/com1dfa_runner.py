"""Run AvaFrame's com1DFA on an avalanche directory through its Python API.

This file is run as a script by the Python that has ``avaframe`` installed
(``python com1dfa_runner.py REQUEST.json``; nadare.nest_avaframe starts it), so it
imports nothing from nadare: AvaFrame 2.1 needs numpy < 2, and nadare may live in
another environment. The request is a JSON object:

- ``avalanche_dir``: the avalanche directory (its Outputs/ and Work/ are cleaned, as
  ``runCom1DFA.py`` does, and com1DFA writes there);
- ``config``: {section: {key: value}} overrides of com1DFA's configuration (the
  directory's own local_com1DFACfg.ini or Inputs/CFGs, else AvaFrame's defaults);
- ``answer``: where to write the answer, a JSON object with ``simulations`` (the
  simNames com1DFA ran) and ``avaframe_version``.
"""

from __future__ import annotations

import json
import sys
from importlib import metadata


def run(request: dict) -> dict:
    """Run com1DFA as ``request`` asks; the simulations it ran and AvaFrame's version."""
    import avaframe.in3Utils.initializeProject as initialize
    from avaframe.com1DFA import com1DFA
    from avaframe.in3Utils import cfgUtils, logUtils

    avalanche_dir = str(request["avalanche_dir"])
    main = cfgUtils.getGeneralConfig()
    main["MAIN"]["avalancheDir"] = avalanche_dir
    initialize.cleanSingleAvaDir(avalanche_dir, deleteOutput=True)  # also deletes *.log
    logUtils.initiateLogger(avalanche_dir, "nadare_com1DFA")
    config = cfgUtils.getModuleConfig(com1DFA, avalanche_dir, toPrint=False)
    for section, values in request.get("config", {}).items():
        if not config.has_section(section):
            config.add_section(section)
        for key, value in values.items():
            config[section][key] = str(value)
    _, _, _, sims = com1DFA.com1DFAMain(main, cfgInfo=config)
    names = list(sims["simName"]) if "simName" in sims else list(sims.index)
    try:
        version = metadata.version("avaframe")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"simulations": [str(n) for n in names], "avaframe_version": version}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: com1dfa_runner.py REQUEST.json", file=sys.stderr)
        return 2
    with open(argv[1]) as f:
        request = json.load(f)
    answer = run(request)
    with open(request["answer"], "w") as f:
        json.dump(answer, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
