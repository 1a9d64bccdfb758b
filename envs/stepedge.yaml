# Conda environment for stepedge (conda env create -f envs/stepedge.yaml). Python packages come from
# PyPI with the exact versions of envs/requirements.lock; Mitsuba's LLVM variant also needs libLLVM
# (Debian: apt-get install libllvm19; conda: llvmdev/libllvm19 from conda-forge).
name: stepedge
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -c requirements.lock
      - -e ..[render,workflow,test]
