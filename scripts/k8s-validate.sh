#!/usr/bin/env bash
# Checks the Kubernetes manifests of deploy/k8s without a cluster: renders every overlay
# with `kubectl kustomize` (the same rendering `kubectl apply -k` does), validates each
# rendered resource against the Kubernetes $K8S_VERSION schemas with kubernetes-validate
# --strict (unknown fields refused; scripts/python/requirements-k8s.txt), checks that the
# actors' count and their replicas agree, checks the run config with `headstart
# check-config` when a binary is at hand, and checks that the validator refuses two
# deliberately broken variants (a wrong type, an unknown field), so a pass means something.
#
#   scripts/k8s-validate.sh              # exit 0: every check passed; 1: one failed
#   K8S_VERSION=1.33.0 scripts/k8s-validate.sh
#   HEADSTART_BIN=target/debug/headstart scripts/k8s-validate.sh
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
k8s=$root/deploy/k8s
K8S_VERSION=${K8S_VERSION:-1.31.0}
python=${HEADSTART_PYTHON:-$root/.venv/bin/python}
validate=$(dirname "$python")/kubernetes-validate
step() { echo "[k8s-validate] $*"; }
fail() { echo "[k8s-validate] FAIL: $*" >&2; exit 1; }

command -v kubectl >/dev/null || fail "no kubectl (its built-in kustomize renders the overlays)"
[[ -x $validate ]] || fail "no $validate (scripts/setup.sh installs scripts/python/requirements-k8s.txt)"
out=$(mktemp -d /tmp/headstart-k8s.XXXXXX)
trap 'rm -rf "$out"' EXIT

for overlay in "$k8s"/overlays/*/; do
    name=$(basename "$overlay")
    kubectl kustomize "$overlay" > "$out/$name.yaml" || fail "kubectl kustomize $overlay"
    "$validate" --strict --quiet -k "$K8S_VERSION" "$out/$name.yaml" \
        || fail "overlay $name does not validate against Kubernetes $K8S_VERSION"
    # Every rendered resource was looked at, and the actors' settings agree: HEADSTART_ACTORS
    # is the Deployment's replicas (or, autoscaled, the autoscaler's maxReplicas).
    "$python" - "$out/$name.yaml" <<'PY' || fail "overlay $name: inconsistent (above)"
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
kinds = sorted(d["kind"] for d in docs)
by = {(d["kind"], d["metadata"]["name"].rsplit("-", 1)[0] if d["kind"] == "ConfigMap" else d["metadata"]["name"]): d for d in docs}
need = [("StatefulSet", "headstart-buffer-server"), ("StatefulSet", "headstart-learner"),
        ("Deployment", "headstart-actor"), ("Service", "headstart-buffer-server"),
        ("ConfigMap", "headstart-env"), ("ConfigMap", "headstart-config")]
missing = [n for n in need if n not in by]
assert not missing, f"missing {missing}"
actors = int(by[("ConfigMap", "headstart-env")]["data"]["HEADSTART_ACTORS"])
hpa = by.get(("HorizontalPodAutoscaler", "headstart-actor"))
replicas = hpa["spec"]["maxReplicas"] if hpa else by[("Deployment", "headstart-actor")]["spec"]["replicas"]
assert actors == replicas, f"HEADSTART_ACTORS {actors} != actor replicas {replicas}"
print(f"{len(docs)} resources: {', '.join(kinds)}")
PY
    step "ok: overlay $name renders and validates against Kubernetes $K8S_VERSION (strict)"
done

bin=${HEADSTART_BIN:-$root/target/debug/headstart}
if [[ -x $bin ]]; then
    (cd "$root" && "$bin" check-config "$k8s/base/headstart.toml" >/dev/null) \
        || fail "headstart check-config deploy/k8s/base/headstart.toml"
    step "ok: headstart check-config deploy/k8s/base/headstart.toml"
else
    step "run config not checked: no headstart binary at $bin"
fi

# The validator must refuse what is wrong: a port that is not a number, and a field the
# schema does not have (a typo'd `replica:`).
sed 's/containerPort: 50051/containerPort: fifty/' "$out/cpu.yaml" > "$out/bad-type.yaml"
sed 's/^  replicas: 2$/  replicas: 2\n  replica: 2/' "$out/cpu.yaml" > "$out/bad-field.yaml"
for bad in bad-type bad-field; do
    cmp -s "$out/cpu.yaml" "$out/$bad.yaml" && fail "$bad: the corruption did not apply"
    if "$validate" --strict --quiet -k "$K8S_VERSION" "$out/$bad.yaml" > "$out/$bad.log" 2>&1; then
        fail "kubernetes-validate accepted the broken manifest $bad"
    fi
    step "ok: broken manifest refused: $(grep -m1 ERROR "$out/$bad.log" | sed 's/.*: spec/spec/')"
done
step "PASS"
