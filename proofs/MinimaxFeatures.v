(** * Theorem 3: the episodic minimax bound with features (thesis eqs. 4.7-4.10).

    [Phi i j] is feature [j < k] of state-action pair [i < n]; [featT n Phi mu] is the feature
    expectation [Phi^T mu] (a vector of length [k]); the reward of weights [w] is [R = Phi w], i.e.
    [R i = sum_j w j * Phi i j] (eq. 4.5), and the value of an occupancy is [J_w(mu) = mu . R] (eq. 4.4).
    [eps = ||Phi^T (mu_exp - mu_hat)||_1]; [mu_IL] minimises [||Phi^T (mu - mu_hat)||_1] over a set [K]
    (the flow polytope) containing [mu_exp].

    Written proof: proofs/minimax_feature_bound.md.  Numerical test:
    tests/imitation/test_bounds.py::test_minimax_feature_bound. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums DualNorm DistributionMatching.
Open Scope R_scope.

Definition featT (n : nat) (Phi : nat -> nat -> R) (mu : nat -> R) : nat -> R :=
  fun j => sum n (fun i => Phi i j * mu i).

Definition reward_of (k : nat) (Phi : nat -> nat -> R) (w : nat -> R) : nat -> R :=
  fun i => sum k (fun j => w j * Phi i j).

Definition J (n k : nat) (Phi : nat -> nat -> R) (w mu : nat -> R) : R := dot n mu (reward_of k Phi w).

(** [J_w(mu) = w . Phi^T mu]: the value is linear in the feature expectation. *)
Lemma J_as_features : forall n k Phi w mu, J n k Phi w mu = dot k w (featT n Phi mu).
Proof.
  intros n k Phi w mu. unfold J, dot, reward_of, featT.
  transitivity (sum n (fun i => sum k (fun j => w j * (Phi i j * mu i)))).
  - apply sum_ext. intros i _. rewrite Rmult_comm, <- sum_scal_r. apply sum_ext. intros. ring.
  - rewrite sum_swap. apply sum_ext. intros j _. rewrite <- sum_scal_l. reflexivity.
Qed.

Lemma featT_sub : forall n Phi u v j, featT n Phi (vsub u v) j = featT n Phi u j - featT n Phi v j.
Proof.
  intros. unfold featT, vsub. rewrite <- sum_minus. apply sum_ext. intros. ring.
Qed.

(** The minimax objective equals the l1 norm (eq. 4.8 applied to [beta = Phi^T (mu - mu_hat)]). *)
Theorem minimax_objective_is_l1 : forall n k Phi (mu mu_hat : nat -> R),
  is_lub (fun y => exists w, in_linf_ball k w /\ y = J n k Phi w mu - J n k Phi w mu_hat)
         (norm1 k (featT n Phi (vsub mu mu_hat))).
Proof.
  intros n k Phi mu mu_hat.
  assert (E : forall w, J n k Phi w mu - J n k Phi w mu_hat = dot k w (featT n Phi (vsub mu mu_hat))).
  { intros w. rewrite !J_as_features. unfold dot. rewrite <- sum_minus. apply sum_ext. intros j _.
    rewrite featT_sub. ring. }
  destruct (dual_norm_sup k (featT n Phi (vsub mu mu_hat))) as [Hub Hleast]. split.
  - intros y [w [Hw ->]]. rewrite E. apply Hub. exists w. split; [exact Hw | reflexivity].
  - intros b Hb. apply Hleast. intros y [w [Hw ->]]. rewrite <- E. apply Hb. exists w.
    split; [exact Hw | reflexivity].
Qed.

(** The bound: [|J_w(mu_IL) - J_w(mu_exp)| <= 2 eps] for every [||w||_inf <= 1]. *)
Theorem minimax_feature_bound :
  forall n k (Phi : nat -> nat -> R) (K : (nat -> R) -> Prop) (mu_exp mu_hat mu_IL w : nat -> R),
  is_minimiser K (fun mu => norm1 k (featT n Phi (vsub mu mu_hat))) mu_IL ->
  K mu_exp ->
  in_linf_ball k w ->
  Rabs (J n k Phi w mu_IL - J n k Phi w mu_exp) <= 2 * norm1 k (featT n Phi (vsub mu_exp mu_hat)).
Proof.
  intros n k Phi K mu_exp mu_hat mu_IL w [_ Hmin] HK Hw.
  set (eps := norm1 k (featT n Phi (vsub mu_exp mu_hat))).
  assert (Hexp : norm1 k (vsub (featT n Phi mu_exp) (featT n Phi mu_hat)) <= eps).
  { unfold eps, norm1. right. apply sum_ext. intros j _. unfold vsub at 1. rewrite featT_sub. reflexivity. }
  assert (Hil : norm1 k (vsub (featT n Phi mu_IL) (featT n Phi mu_hat)) <= eps).
  { eapply Rle_trans; [|apply (Hmin mu_exp HK)]. right. unfold norm1. apply sum_ext. intros j _.
    unfold vsub at 1. rewrite featT_sub. reflexivity. }
  rewrite !J_as_features.
  rewrite (dot_comm k w (featT n Phi mu_IL)), (dot_comm k w (featT n Phi mu_exp)).
  apply distribution_matching_value_bound with (mu_hat := featT n Phi mu_hat); assumption.
Qed.

(** ** Identity features: the minimax problem is distribution matching (remark after eq. 4.9) *)

Definition identity_features : nat -> nat -> R := fun i j => if Nat.eqb i j then 1 else 0.

Lemma sum_delta_out : forall n j (mu : nat -> R), (n <= j)%nat ->
  sum n (fun i => identity_features i j * mu i) = 0.
Proof.
  induction n as [|n IH]; intros j mu Hj; simpl; [reflexivity|].
  rewrite IH by lia. unfold identity_features.
  destruct (Nat.eqb n j) eqn:E; [apply Nat.eqb_eq in E; lia | ring].
Qed.

Lemma featT_identity : forall n (mu : nat -> R) j, (j < n)%nat -> featT n identity_features mu j = mu j.
Proof.
  induction n as [|n IH]; intros mu j Hj; [lia|]. unfold featT in *. simpl.
  destruct (Nat.eq_dec j n) as [->|Hne].
  - rewrite sum_delta_out by lia. unfold identity_features. rewrite Nat.eqb_refl. ring.
  - rewrite IH by lia. unfold identity_features.
    destruct (Nat.eqb n j) eqn:E; [apply Nat.eqb_eq in E; lia | ring].
Qed.

(** With [Phi = I] the objective is [||mu - mu_hat||_1] and [J_w(mu) = mu . w]: Theorem 3 is Theorem 2. *)
Theorem identity_features_is_distribution_matching : forall n (mu mu_hat w : nat -> R),
  norm1 n (featT n identity_features (vsub mu mu_hat)) = norm1 n (vsub mu mu_hat) /\
  J n n identity_features w mu = dot n mu w.
Proof.
  intros n mu mu_hat w. split.
  - unfold norm1. apply sum_ext. intros j Hj. rewrite featT_identity by exact Hj. reflexivity.
  - rewrite J_as_features, dot_comm. unfold dot. apply sum_ext. intros j Hj.
    rewrite featT_identity by exact Hj. reflexivity.
Qed.
