(** * Theorem 2: the distribution-matching bound (thesis eq. 3.19, Theorem 3.1.3).

    Occupancy measures are vectors of length [n] (one entry per state-action pair, flattened);
    a reward with [|r_i| <= 1] is a vector in the l_inf unit ball; the value of an occupancy [mu]
    for reward [r] is [mu . r] (in safeopt's scaling: (1 - gamma) V for discounted problems, V itself
    for episodic ones; see proofs/distribution_matching_bound.md).

    Written proof: proofs/distribution_matching_bound.md.  Numerical test:
    tests/imitation/test_bounds.py::test_distribution_matching_bound. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums DualNorm.
Open Scope R_scope.

(** [x] minimises [f] over the set [K]. *)
Definition is_minimiser (K : (nat -> R) -> Prop) (f : (nat -> R) -> R) (x : nat -> R) : Prop :=
  K x /\ forall y, K y -> f x <= f y.

(** The bound as stated in the issue: both occupancies within [eps] of the estimate in l1. *)
Theorem distribution_matching_bound : forall n (mu_exp mu_hat mu_dm r : nat -> R) (eps : R),
  norm1 n (vsub mu_exp mu_hat) <= eps ->
  norm1 n (vsub mu_dm mu_hat) <= eps ->
  in_linf_ball n r ->
  Rabs (dot n (vsub mu_dm mu_exp) r) <= 2 * eps.
Proof.
  intros n mu_exp mu_hat mu_dm r eps Hexp Hdm Hr.
  rewrite dot_comm. eapply Rle_trans; [apply dual_norm_upper_abs; exact Hr|].
  eapply Rle_trans; [apply (norm1_triangle n mu_dm mu_hat mu_exp)|].
  rewrite (norm1_sym n mu_hat mu_exp). lra.
Qed.

(** The same bound written as a difference of values. *)
Theorem distribution_matching_value_bound : forall n (mu_exp mu_hat mu_dm r : nat -> R) (eps : R),
  norm1 n (vsub mu_exp mu_hat) <= eps ->
  norm1 n (vsub mu_dm mu_hat) <= eps ->
  in_linf_ball n r ->
  Rabs (dot n mu_dm r - dot n mu_exp r) <= 2 * eps.
Proof.
  intros. rewrite <- dot_sub_l. eapply distribution_matching_bound; eassumption.
Qed.

(** As the thesis uses it: [mu_dm] minimises the l1 distance to [mu_hat] over a set [K] (the flow
    polytope) that contains the expert's occupancy, so the second hypothesis (eq. 3.20) follows. *)
Theorem distribution_matching_bound_minimiser :
  forall n (K : (nat -> R) -> Prop) (mu_exp mu_hat mu_dm r : nat -> R) (eps : R),
  is_minimiser K (fun mu => norm1 n (vsub mu mu_hat)) mu_dm ->
  K mu_exp ->
  norm1 n (vsub mu_exp mu_hat) <= eps ->
  in_linf_ball n r ->
  Rabs (dot n mu_dm r - dot n mu_exp r) <= 2 * eps.
Proof.
  intros n K mu_exp mu_hat mu_dm r eps [_ Hmin] HK Hexp Hr.
  apply distribution_matching_value_bound with (mu_hat := mu_hat); try assumption.
  eapply Rle_trans; [apply Hmin; exact HK | exact Hexp].
Qed.
