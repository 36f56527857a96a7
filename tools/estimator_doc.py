"""Compose docs/estimator.md from the report's tables and the text template:
python tools/estimator_report.py > report.md && python tools/estimator_doc.py report.md"""
import sys
from pathlib import Path
HERE = Path(__file__).resolve().parent
rep=open(sys.argv[1]).read().replace("\ndone\n","\n")
sections=rep.split("\n## ")
man=sections[0]
figs="\n".join(f"![{n}](figures/est_{n}.png)" for n in ("uturn_full","slalom","turn_25kmh","cross_slope","boom_moving","turn_13kmh","uturn_half","uturn_empty"))
doc=(HERE / 'estimator_doc_template.md').read_text()
doc=doc.replace("@@MAN@@", man.split("\n",1)[1]).replace("@@FIGS@@", figs)
doc=doc.replace("@@STATIC@@", sections[3].split("\n",1)[1]).replace("@@OBS@@", sections[1].split("\n",1)[1]).replace("@@SENS@@", sections[2].split("\n",1)[1])
(HERE.parent / 'docs' / 'estimator.md').write_text(doc)
