"""The CVPR 2025 paper's other baselines: registered so `eval.py` lists them, skipped with where their weights are.

Each needs its authors' trained network (or, for the VGG-based fusion, an ImageNet VGG-19 and MATLAB helper
code), which this project neither has nor implements; `eval.py` names each in its "skipped" lines and in
`counts.json` with the reason below (sources looked up in the authors' public repositories).  The paper's
depth table reports DPSNet at 7.633 m RMSE, which the report shows beside it.
"""

from __future__ import annotations

# name -> (label, source (paper, code), reason it is skipped); `methods.py` builds the registry rows from it
EXTERNAL_BASELINES: dict[str, tuple[str, str, str]] = {
    "raft-darkvision": (
        "RAFT-Stereo / DarkVision fusion",
        "DarkVisionNet (DVN), 'Low-light imaging via RGB-NIR fusion with deep inconsistency prior', "
        "arXiv 2303.06834; code github.com/megvii-research/DVN",
        "needs DarkVisionNet's trained weights: github.com/megvii-research/DVN publishes code only (no weights "
        "file; its README trains them on the Dark Vision Dataset), and no JAX port of DVN exists here"),
    "raft-vgg": (
        "RAFT-Stereo / VGG-19 fusion (Li et al. 2018)",
        "Li, Wu, Kittler, 'Infrared and visible image fusion using a deep learning framework', ICPR 2018, "
        "arXiv 1804.06992; code github.com/hli1221/imagefusion_deeplearning (fusion_method_multi_layers.m)",
        "needs the ImageNet VGG-19 of MatConvNet (imagenet-vgg-verydeep-19.mat, "
        "www.vlfeat.org/matconvnet/pretrained/) and the repository's MATLAB helpers (lowpass, fusion_strategy, "
        "extract_l1_feature), which its stored version does not contain; not ported here"),
    "cs-stereo": (
        "CS-Stereo (Zhi et al. 2018)",
        "Zhi, Pires, Hebert, Narasimhan, 'Deep material-aware cross-spectral stereo matching', CVPR 2018; "
        "code github.com/tiancheng-zhi/cs-stereo",
        "needs the authors' PyTorch network and weights: "
        "platformpgh.cs.cmu.edu/tzhi/RGBNIRStereoRelease/pretrained.pth (README 'Pretrained Model'); "
        "the network is not ported here"),
    "cspd": (
        "CSPD (Guo et al. 2023)",
        "Guo et al., IEEE Transactions on Intelligent Transportation Systems (T-ITS), 2023, as cited in the CVPR "
        "2025 paper's bibliography",
        "needs the authors' trained network; no public code or weights for it were found here, and it is not "
        "ported"),
    "dpsnet": (
        "DPS-Net (Tian et al. 2023)",
        "Tian et al., DPS-Net, ICCV 2023: deep polarimetric stereo depth estimation extending RAFT-Stereo, as "
        "cited in the CVPR 2025 paper (not Im et al.'s 2019 plane-sweep DPSNet)",
        "needs the authors' trained network (a polarimetric extension of RAFT-Stereo, trained on their data); "
        "no public weights were found here and it is not ported"),
}
